"""The board endpoint: bytes in, bytes out. Every transport is a thin shell around it.

    ep = BoardEndpoint()
    reply = ep.feed(received_bytes, now_us)   # bytes to send back to the host
    reply += ep.tick(now_us)                  # call every loop: the sensor watchdog

- SENSOR -> one pipeline step -> COMMAND (and TIMING every ``timing_every`` steps).
- PING -> HELLO; REQUEST -> HELLO / STATUS / GRID / TIMING / FENCE_STATE / GOAL_STATE; RESET ->
  clears map, home and goal (the fence stays); FENCE -> sets the geofence (shared_algos.fence) ->
  FENCE_STATE; GOAL -> sets the goal (shared_algos.planner.set_goal) -> GOAL_STATE, after one ERROR naming why
  it was refused (goal_out_of_range, goal_at_vehicle, goal_no_home; the board then has no goal).
  A GOAL_STATE is also sent after every step whose goal status changed (reached, unreachable).
- Rejected input (bad CRC, version, type, length, overflow, impossible payload) -> one ERROR frame
  per rejection, with the running count; STATUS carries all the counters.
- A SENSOR frame back in time or repeating the last t_us is not stepped: the clock holds and the
  COMMAND (the arbiter on the last records) carries FLAG_CLOCK_FAULT. A step that raises -> one
  ERROR step_failed frame and a hover COMMAND (FLAG_STEP_FAILED): the board keeps answering.
- Watchdog: when no SENSOR frame arrived for pipeline.watchdog_timeout_us, ``tick`` emits the
  arbiter's watchdog COMMAND (hover: neutral sticks, last throttle, FLAG_SENSOR_STALE) every
  ``stale_period_us``, so a board on a dead link holds position instead of repeating its last
  steering command.
"""
from shared_algos import protocol as P
from shared_algos.params import Config
from shared_algos.pipeline import Pipeline

FIRMWARE_VERSION = 0x0100  # 1.0

ACCEPT = (P.MSG_PING, P.MSG_SENSOR, P.MSG_REQUEST, P.MSG_RESET, P.MSG_FENCE, P.MSG_GOAL)


class BoardEndpoint:
    def __init__(self, config=None, board_kind=P.BOARD_PYTHON, clock_us=None, timing_every=10,
                 stale_period_us=100000):
        self.pipeline = Pipeline(config if config is not None else Config(), clock_us)
        self.config = self.pipeline.config
        self.board_kind = board_kind
        self.timing_every = timing_every
        self.stale_period_us = stale_period_us
        self.decoder = P.Decoder(accept=ACCEPT)
        self.encoder = P.Encoder()
        self.sensor = P.Message(P.MSG_SENSOR)
        self.command = P.Message(P.MSG_COMMAND)
        self.goal = P.Message(P.MSG_GOAL)
        self.goal_state = P.Message(P.MSG_GOAL_STATE)
        self.goal_refused = 0     # GOAL frames refused (ERROR goal_*)
        self._goal_status = P.GOAL_NONE   # the status the host last heard
        self.bad_payload = 0
        self.step_errors = 0      # SENSOR frames whose step raised (ERROR step_failed)
        self.watchdog_trips = 0
        self.last_sensor_us = -1
        self.sensor_time_us = 0
        self._last_t_us = -1
        self.stale = False
        self._last_stale_emit_us = 0
        self._counts = [0] * 7   # last seen totals per ERR_* code
        self._grid_nibbles = bytearray(P.GRID_SIZE_MAX * P.GRID_SIZE_MAX // 2)
        from shared_algos.params import board_table_crc
        self.params_crc = board_table_crc()

    # --- input --------------------------------------------------------------------------------
    def feed(self, data, now_us):
        out = bytearray()
        d = self.decoder
        step = d.capacity // 2
        for i in range(0, len(data), step):
            # half a buffer at a time, decoding in between: a long burst never overflows
            d.feed(data[i:i + step])
            self._errors(out)
            while True:
                f = d.poll()
                self._errors(out)
                if f is None:
                    break
                self._handle(f[0], f[2], now_us, out)
        return bytes(out)

    def _handle(self, msg_type, payload, now_us, out):
        if msg_type == P.MSG_SENSOR:
            m = P.unpack_payload(msg_type, payload, self.sensor)
            self.last_sensor_us = now_us
            self.stale = False
            # The pipeline runs on the sensor clock (the frames' t_us, extended past its 32-bit
            # wrap): sonar, GPS and RC timeouts are in the time the samples were taken, also when
            # a simulator runs faster than real time. The watchdog (tick) uses the board's clock.
            # A frame back in time (by less than 2^31 us) or repeating the last t_us leaves that
            # clock where it is and is not stepped (FLAG_CLOCK_FAULT).
            late = False
            if self._last_t_us < 0:
                self.sensor_time_us = 0
            else:
                d = (m.t_us - self._last_t_us) & 0xFFFFFFFF
                late = d == 0 or d >= 0x80000000
                if not late:
                    self.sensor_time_us += d
            if not late:
                self._last_t_us = m.t_us
            self._step(m, late, out)
            out.extend(self.encoder.encode(self.pipeline.fill_command(self.command, m.t_us)))
            pln = self.pipeline.planner
            if pln is not None and pln.plan.status != self._goal_status:
                out.extend(self.encoder.encode(self.goal_state_message()))
            if not late and self.timing_every and self.pipeline.loops % self.timing_every == 0:
                out.extend(self.encoder.encode(self.timing_message()))
        elif msg_type == P.MSG_PING:
            m = P.unpack_payload(msg_type, payload)
            out.extend(self.encoder.encode(self.hello(m.token)))
        elif msg_type == P.MSG_REQUEST:
            what = payload[0]
            if what == P.REQ_HELLO:
                out.extend(self.encoder.encode(self.hello(0)))
            elif what == P.REQ_STATUS:
                out.extend(self.encoder.encode(self.status_message()))
            elif what == P.REQ_GRID:
                out.extend(self.encoder.encode(self.grid_message()))
            elif what == P.REQ_TIMING:
                out.extend(self.encoder.encode(self.timing_message()))
            elif what == P.REQ_FENCE:
                out.extend(self.encoder.encode(self.fence_message()))
            elif what == P.REQ_GOAL:
                out.extend(self.encoder.encode(self.goal_state_message()))
            else:
                self._bad_payload(out, msg_type)
        elif msg_type == P.MSG_RESET:
            what = payload[0]
            if what in (1, 2):
                self.pipeline.reset()
                self._goal_status = P.GOAL_NONE
            else:
                self._bad_payload(out, msg_type)
        elif msg_type == P.MSG_FENCE:
            m = P.unpack_payload(msg_type, payload)
            try:
                self.pipeline.fence.set(m.enabled, m.north_min_cm, m.north_max_cm, m.east_min_cm,
                                        m.east_max_cm, m.margin_cm)
            except ValueError:
                self._bad_payload(out, msg_type)   # the fence in force is kept
                return
            out.extend(self.encoder.encode(self.fence_message()))
        elif msg_type == P.MSG_GOAL:
            m = P.unpack_payload(msg_type, payload, self.goal)
            from shared_algos import planner as goal
            code = goal.set_goal(self.pipeline, m.lat_e7, m.lon_e7, m.radius_cm)
            if code:
                self.goal_refused += 1
                out.extend(self.encoder.encode(P.Message(
                    P.MSG_ERROR, code=code, detail=P.MSG_GOAL, count=self.goal_refused & 0xFFFF)))
            out.extend(self.encoder.encode(self.goal_state_message()))

    def _step(self, m, late, out):
        """One pipeline step (or, for a late frame, the arbiter on the last records). A step that
        raises costs one ERROR step_failed frame and a hover COMMAND; the board keeps answering."""
        p = self.pipeline
        try:
            if late:
                p.clock_fault(self.sensor_time_us)
            else:
                p.step(m, self.sensor_time_us)
        except Exception:   # noqa: BLE001 - a board never goes silent
            self.step_errors += 1
            out.extend(self.encoder.encode(P.Message(
                P.MSG_ERROR, code=P.ERR_STEP_FAILED, detail=P.MSG_SENSOR, count=self.step_errors & 0xFFFF)))
            p.step_failed(self.sensor_time_us)

    def _bad_payload(self, out, msg_type):
        self.bad_payload += 1
        out.extend(self.encoder.encode(P.Message(
            P.MSG_ERROR, code=P.ERR_BAD_PAYLOAD, detail=msg_type, count=self.bad_payload & 0xFFFF)))

    def _errors(self, out):
        d = self.decoder
        totals = (0, d.bad_crc, d.bad_version, d.unknown_type, d.bad_length, d.overflow)
        for code in range(1, 6):
            if totals[code] != self._counts[code]:
                self._counts[code] = totals[code]
                out.extend(self.encoder.encode(P.Message(
                    P.MSG_ERROR, code=code, detail=d.last_error_detail & 0xFFFF,
                    count=totals[code] & 0xFFFF)))

    # --- watchdog -----------------------------------------------------------------------------
    def tick(self, now_us):
        """Emit a hover COMMAND while sensor input is stale (rate-limited); else nothing."""
        timeout = self.pipeline.settings.watchdog_timeout_us
        if self.last_sensor_us < 0:
            since = now_us  # never had input: stale once the timeout has passed since start
        else:
            since = now_us - self.last_sensor_us
        if since <= timeout:
            return b""
        if not self.stale:
            self.stale = True
            self.watchdog_trips += 1
            self._last_stale_emit_us = now_us - self.stale_period_us
        if now_us - self._last_stale_emit_us < self.stale_period_us:
            return b""
        self._last_stale_emit_us = now_us
        p = self.pipeline
        p.watchdog(now_us)
        return self.encoder.encode(p.fill_command(self.command, self.sensor.t_us))

    # --- replies ------------------------------------------------------------------------------
    def hello(self, token):
        return P.Message(P.MSG_HELLO, token=token, protocol_version=P.PROTOCOL_VERSION,
                         board_kind=self.board_kind, firmware_version=FIRMWARE_VERSION,
                         params_crc=self.params_crc, sonar_count=self.pipeline.n_sonars,
                         grid_size=self.pipeline.grid.size)

    def status_message(self):
        d = self.decoder
        return P.Message(P.MSG_STATUS, frames_ok=d.frames_ok & 0xFFFFFFFF,
                         bad_crc=d.bad_crc & 0xFFFF, bad_version=d.bad_version & 0xFFFF,
                         unknown_type=d.unknown_type & 0xFFFF, bad_length=d.bad_length & 0xFFFF,
                         overflow=d.overflow & 0xFFFF, garbage=d.garbage & 0xFFFFFFFF,
                         seq_gaps=d.seq_gaps & 0xFFFF, bad_payload=self.bad_payload & 0xFFFF,
                         watchdog_trips=self.watchdog_trips & 0xFFFF,
                         seq_duplicates=d.seq_duplicates & 0xFFFF,
                         seq_reordered=d.seq_reordered & 0xFFFF)

    def grid_message(self):
        g = self.pipeline.grid
        P.pack_grid_nibbles(g.cert, g.size, self._grid_nibbles)
        return P.Message(P.MSG_GRID, origin_n=_i16(g.origin_n), origin_e=_i16(g.origin_e),
                         size=g.size, cell_cm=g.cell_cm, cert_nibbles=list(self._grid_nibbles))

    def fence_message(self):
        f = self.pipeline.fence
        return P.Message(P.MSG_FENCE_STATE, enabled=f.enabled, margin_cm=f.margin_cm & 0xFFFF,
                         north_min_cm=f.north_min_cm, north_max_cm=f.north_max_cm,
                         east_min_cm=f.east_min_cm, east_max_cm=f.east_max_cm)

    def goal_state_message(self):
        """GOAL_STATE of the goal in force; the host has now heard this status."""
        from shared_algos import planner as goal
        goal.fill_goal_state(self.pipeline, self.goal_state)
        self._goal_status = self.goal_state.status
        return self.goal_state

    def timing_message(self):
        p = self.pipeline
        return P.Message(P.MSG_TIMING, loops=p.loops & 0xFFFFFFFF, unit=P.TIMING_US,
                         stage=[v & 0xFFFFFFFF for v in p.timing_us])


def _i16(v):
    if v > 32767:
        return 32767
    if v < -32768:
        return -32768
    return v

"""The FLIGHT firmware at its pins, measured with simavr's cycle stamps (docs/avr.md):

    python -m host.avr_flight_bench [--seconds 20] [--seed 1000000] [--json out/avr-flight-bench.json]
    make avr-flight-bench

One run of flight.elf in avrsim/flight_harness.c with every peripheral attached and busy: each
50 ms the ranges are drawn anew (uniform over each sonar's limits, one in ten nothing in range),
the IMU counts, the GPS fix and the sticks move, so the pin-change, Timer0, USART0/1/2 (the GPS
bytes, the TELEM stream), TWI and Timer3/4 (servo) interrupts are all active. From the event log:

- echo range error: |the firmware's reading - the range its echo pulse encoded| (cm), over every
  fresh reading, at the 50th and 99th percentile and the worst;
- the loop's period and jitter: the cycles between step marks (GPIOR0 210);
- echo -> servo latency: from an echo's falling edge (the reading complete) to the rising edge
  of the first servo pulse after the step that used it (the pulse that carries its outputs);
- servo widths: each captured pulse against Outputs.out_us of the latest step before it;
- static SRAM (avr-size) and the stack's high-water mark (painted 0xC5, scanned at the end);
- the TELEM stream decoded by pymavlink: frames, errors, sequence gaps, rates.
Exit 1 when a figure misses its issue-15 target (range p99 <= 2 cm, servo <= 5 us, SRAM <= 3072 B,
TELEM rates within 10 %).
"""
import argparse
import bisect
import json
import os
import random
import sys
import tempfile

from avrsim import flight, sim
from shared_algos import mavlink as M
from shared_algos.sonar_layout import DEFAULT_LAYOUT, RANGE_NO_ECHO, SonarLayout

CYC_PER_US = sim.F_CPU_HZ // 1000000
STEP_US = 50000
TARGET_RANGE_P99_CM = 2
TARGET_SERVO_US = 5
TARGET_SRAM_BYTES = 3072
TARGET_RATE_FRACTION = 0.1


def percentile(values, q):
    v = sorted(values)
    if not v:
        return None
    k = min(len(v) - 1, max(0, int(round(q / 100.0 * (len(v) - 1)))))
    return v[k]


def busy_truth(rng, t_s, truth, layout):
    """Redraw what the peripherals present: ranges, IMU counts, GPS fix, sticks."""
    for i in range(layout.count):
        truth.range_cm[i] = RANGE_NO_ECHO if rng.random() < 0.1 else rng.randint(layout.min_cm[i], layout.max_cm[i])
    truth.accel = [rng.randint(-200, 200), rng.randint(-200, 200), 4096 + rng.randint(-100, 100)]
    truth.gyro = [rng.randint(-300, 300) for _ in range(3)]
    truth.mag = [210 + rng.randint(-20, 20), -35 + rng.randint(-20, 20), -380 + rng.randint(-20, 20)]
    truth.lat_e7 = 249681234 + int(t_s * 90)
    truth.lon_e7 = 1211955555 + int(t_s * 40)
    truth.fix, truth.sats = True, 9
    truth.speed_cm_s, truth.course_cdeg = 100 + rng.randint(0, 50), rng.randint(0, 35999)
    truth.rc_us = [1100 + rng.randint(0, 500), 1508 + rng.randint(-300, 300), 1508 + rng.randint(-300, 300),
                   1508 + rng.randint(-200, 200), 1900, 1500, 1500, 1500]


def parse_events(path):
    """The harness's event log by kind; a RANGE row gets the index of the STEP it follows."""
    ev = {"STEP": [], "RANGE": []}
    with open(path) as f:
        for line in f:
            p = line.split()
            row = p[1:] + ([str(len(ev["STEP"]) - 1)] if p[0] == "RANGE" else [])
            ev.setdefault(p[0], []).append(row)
    return ev


def fly(seconds, seed):
    layout = SonarLayout(DEFAULT_LAYOUT)
    rng = random.Random(seed)
    fd, path = tempfile.mkstemp(prefix="avr-flight-", suffix=".events")
    os.close(fd)
    board = flight.FlightBoard(events=path, stack=True, seed=seed)
    telem = []   # (cycle at the end of the period, bytes)
    try:
        board.open()
        truth = flight.PinTruth(layout.count)
        for k in range(int(round(seconds * 1e6 / STEP_US))):
            busy_truth(rng, k * STEP_US / 1e6, truth, layout)
            board.set_truth(truth)
            rep = board.run(STEP_US)
            telem.append((rep.cycle, rep.telem))
        stderr = board.close()
        ev = parse_events(path)
    finally:
        board.close()
        os.remove(path)
    return ev, telem, stderr


def range_errors(ev):
    """|reading - encoded range| per fresh reading; a pulse at or beyond the sonar's maximum (the
    HC-SR04's 38 ms no-echo pulse, the MB1240's 765 cm 'nothing seen') must read RANGE_NO_ECHO."""
    max_cm = SonarLayout(DEFAULT_LAYOUT).max_cm
    err = []
    no_echo_wrong = 0
    for i, meas, model, _step in ev["RANGE"]:
        meas, model = int(meas), int(model)
        if model == -1 or model >= max_cm[int(i)]:
            no_echo_wrong += meas != RANGE_NO_ECHO
        elif model >= 0:
            err.append(abs(meas - model))
    return err, no_echo_wrong


def steps(ev):
    return [(int(b), int(e), [int(x) for x in o]) for b, e, _m, _f, *o in ev["STEP"]]


def loop_figures(st):
    begins = [b for b, _e, _o in st]
    periods = [(b - a) / CYC_PER_US for a, b in zip(begins, begins[1:])]
    mean = sum(periods) / len(periods)
    dev = [p - STEP_US for p in periods]
    sd = (sum((p - mean) ** 2 for p in periods) / len(periods)) ** 0.5
    work = [(e - b) / CYC_PER_US for b, e, _o in st]
    return {"steps": len(st), "period_mean_us": round(mean, 1), "period_sd_us": round(sd, 1),
            "period_min_us": round(min(periods), 1), "period_max_us": round(max(periods), 1),
            "jitter_max_us": round(max(abs(d) for d in dev), 1),
            "step_work_us_max": round(max(work), 1), "step_work_us_median": round(percentile(work, 50), 1)}


def latency_figures(ev, st):
    """Echo fall -> the rising edge of the first roll (ch2) servo pulse after the end of the step
    that took the reading (the first step where that sonar's reading is fresh)."""
    falls = {}
    for i, _tr, _tf, _rise, fall, _cm in ev["ECHO"]:
        falls.setdefault(int(i), []).append(int(fall))
    rises = sorted(int(r) for k, r, _f, _w in ev["SERVO"] if int(k) == 1)
    out = []
    for i, _meas, _model, j in ev["RANGE"]:
        begin, end, _o = st[int(j)]
        f = falls.get(int(i), [])
        n = bisect.bisect_left(f, begin)
        k = bisect.bisect_right(rises, end)
        if n and k < len(rises):
            out.append((rises[k] - f[n - 1]) / CYC_PER_US / 1000.0)
    return {"n": len(out), "min_ms": round(min(out), 2), "median_ms": round(percentile(out, 50), 2),
            "p99_ms": round(percentile(out, 99), 2), "max_ms": round(max(out), 2)}


def servo_figures(ev, st):
    ends = [e for _b, e, _o in st]
    worst = 0.0
    n = 0
    for k, rise, _fall, w100 in ev["SERVO"]:
        rise = int(rise)
        j = bisect.bisect_left(ends, rise) - 1
        if j < 0:
            continue
        meant = [st[j][2][int(k)]]
        if j + 1 < len(st) and st[j + 1][1] - rise < 2000:   # the OCR written just before the mark
            meant.append(st[j + 1][2][int(k)])
        d = min(abs(int(w100) / 100.0 - m) for m in meant)
        worst = max(worst, d)
        n += 1
    return {"pulses": n, "max_error_us": round(worst, 2)}


def telem_figures(telem):
    from pymavlink.dialects.v20 import common as mavlink2
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = False
    by = {}
    seq_gaps = 0
    last = None
    n = 0
    for cycle, data in telem:
        for m in mav.parse_buffer(data) or ():
            by.setdefault(m.get_type(), []).append(cycle)
            if last is not None and m.get_seq() != (last + 1) & 0xFF:
                seq_gaps += 1
            last = m.get_seq()
            n += 1
    rates = {}
    for name, cyc in by.items():
        if len(cyc) > 1 and cyc[-1] > cyc[0]:
            rates[name] = round((len(cyc) - 1) * sim.F_CPU_HZ / (cyc[-1] - cyc[0]), 3)
    return {"frames": n, "receive_errors": mav.total_receive_errors, "seq_gaps": seq_gaps, "rate_hz": rates}


def measure(seconds=20.0, seed=1000000):
    from host.avr_bench import avr_size
    ev, telem, stderr = fly(seconds, seed)
    err, no_echo_wrong = range_errors(ev)
    st = steps(ev)
    stack = None
    for line in stderr.splitlines():
        if line.startswith("STACK "):
            stack = int(line.split()[1])
    size = avr_size(sim.elf("flight"))
    return {"seconds": seconds, "seed": seed,
            "range_error_cm": {"n": len(err), "p50": percentile(err, 50), "p99": percentile(err, 99),
                               "max": max(err), "no_echo_misread": no_echo_wrong},
            "loop": loop_figures(st), "echo_to_servo": latency_figures(ev, st),
            "servo": servo_figures(ev, st), "telem": telem_figures(telem),
            "sram_bytes": size["sram_bytes"], "flash_bytes": size["flash_bytes"], "stack_bytes": stack}


def failures(r):
    bad = []
    if r["range_error_cm"]["p99"] > TARGET_RANGE_P99_CM or r["range_error_cm"]["no_echo_misread"]:
        bad.append("echo range error p99 %s cm (target <= %d)" % (r["range_error_cm"]["p99"], TARGET_RANGE_P99_CM))
    if r["servo"]["max_error_us"] > TARGET_SERVO_US:
        bad.append("servo width off by %s us (target <= %d)" % (r["servo"]["max_error_us"], TARGET_SERVO_US))
    if r["sram_bytes"] > TARGET_SRAM_BYTES:
        bad.append("static SRAM %d B (target <= %d)" % (r["sram_bytes"], TARGET_SRAM_BYTES))
    t = r["telem"]
    if t["receive_errors"] or t["seq_gaps"]:
        bad.append("TELEM: %d receive errors, %d sequence gaps" % (t["receive_errors"], t["seq_gaps"]))
    for name, hz in (("HEARTBEAT", M.TELEM_HEARTBEAT_HZ), ("OBSTACLE_DISTANCE", M.TELEM_RATE_HZ)):
        got = t["rate_hz"].get(name)
        if got is None or abs(got - hz) > TARGET_RATE_FRACTION * hz:
            bad.append("TELEM %s at %s Hz, configured %d Hz" % (name, got, hz))
    return bad


def table(r):
    e, lp, la, sv, t = r["range_error_cm"], r["loop"], r["echo_to_servo"], r["servo"], r["telem"]
    return "\n".join([
        "FLIGHT firmware at its pins: %.0f s simulated, seed %d" % (r["seconds"], r["seed"]),
        "echo range error     p50 %s cm  p99 %s cm  max %s cm  (%d readings; no-echo misread %d)"
        % (e["p50"], e["p99"], e["max"], e["n"], e["no_echo_misread"]),
        "loop period          mean %.1f us  sd %.1f us  min %.1f  max %.1f  jitter max %.1f us  (%d steps)"
        % (lp["period_mean_us"], lp["period_sd_us"], lp["period_min_us"], lp["period_max_us"],
           lp["jitter_max_us"], lp["steps"]),
        "step work            median %.1f us  max %.1f us" % (lp["step_work_us_median"], lp["step_work_us_max"]),
        "echo -> servo pulse  min %.2f ms  median %.2f ms  p99 %.2f ms  max %.2f ms  (%d echoes)"
        % (la["min_ms"], la["median_ms"], la["p99_ms"], la["max_ms"], la["n"]),
        "servo width          max |captured - out_us| %.2f us  (%d pulses)" % (sv["max_error_us"], sv["pulses"]),
        "memory               static SRAM %d B (target <= %d)  flash %d B  stack high-water %s B"
        % (r["sram_bytes"], TARGET_SRAM_BYTES, r["flash_bytes"], r["stack_bytes"]),
        "TELEM                %d frames, %d errors, %d seq gaps, rates %s"
        % (t["frames"], t["receive_errors"], t["seq_gaps"], json.dumps(t["rate_hz"], sort_keys=True)),
    ])


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m host.avr_flight_bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds (default 20)")
    ap.add_argument("--seed", type=int, default=1000000, help="seed of the drawn inputs (default 1000000)")
    ap.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    a = ap.parse_args(argv)
    if not (1.0 <= a.seconds <= 3600.0):
        sys.stderr.write("error: --seconds must be 1..3600, got %g\n" % a.seconds)
        return 2
    try:
        r = measure(a.seconds, a.seed)
    except sim.SimError as e:
        sys.stderr.write("error: %s\n" % str(e).splitlines()[0])
        return 2
    print(table(r))
    if a.json:
        d = os.path.dirname(a.json)
        if d:
            os.makedirs(d, exist_ok=True)
        with open(a.json, "w") as f:
            json.dump(r, f, indent=1)
            f.write("\n")
    bad = failures(r)
    for b in bad:
        print("MISSED: %s" % b)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())

"""A campaign's results: one row per flight, in a Parquet dataset (a directory of part files).

    store = ResultsStore("out/campaign.parquet")      # created, or opened and checked
    done = store.keys()                               # flight ids already held: skipped on a rerun
    store.append(rows)                                # buffered; written as one part file per flush
    store.flush()

Parquet, not JSON Lines: the columns are typed, so pandas, pyarrow, DuckDB or Spark read a
campaign of 10^5 flights as a table without parsing (``pandas.read_parquet(path)``). Appends stay
cheap and safe because each flush writes a new part file under a temporary name and renames it
into place: a campaign stopped at any instant leaves only whole parts, and a rerun skips the
flights they hold. Every part carries the store's format version and the code revision that
flew it; a store of another format or with other columns is refused, never mixed.
"""
import json
import os
import time

STORE_VERSION = 3
META_FILE = "_store.json"     # pyarrow and pandas skip files starting with '_' or '.'

# (name, type): the columns of every row, in order. Types: str, int, float, bool; None = null.
COLUMNS = (
    ("flight_id", "str"), ("code_rev", "str"),
    ("role", "str"), ("kind", "str"), ("world_seed", "int"), ("seed", "int"),
    ("speed_mps", "float"), ("preset", "str"), ("settings", "str"), ("cell", "str"),
    ("fault", "str"), ("target", "str"), ("profile", "str"), ("rate_hz", "float"), ("fence", "str"),
    ("goal", "str"),
    ("success", "bool"), ("reached_goal", "bool"), ("collisions", "int"),
    ("end_reason", "str"), ("failure", "str"),
    ("min_clearance_m", "float"), ("path_efficiency", "float"), ("flight_time_s", "float"),
    ("goal_distance_m", "float"), ("steps", "int"), ("steer_offset_deg_mean", "float"),
    ("away_from_goal_s", "float"), ("modes", "str"),
    ("roll_reversals_per_min", "float"), ("yaw_reversals_per_min", "float"),
    ("roll_step_p95_us", "float"), ("yaw_step_p95_us", "float"), ("mode_switches_per_min", "float"),
    ("fault_detect_s", "float"),
    ("content", "str"), ("passage_m", "float"),
    ("realtime_factor", "float"), ("wall_s", "float"),
)
COLUMN_NAMES = tuple(n for n, _t in COLUMNS)
# what a flight computed, apart from how long it took: equal for equal jobs on any executor
TIMING_COLUMNS = ("realtime_factor", "wall_s")


class StoreError(Exception):
    """The store cannot be used: another format, other columns, unreadable."""


def _arrow_schema():
    import pyarrow as pa
    types = {"str": pa.string(), "int": pa.int64(), "float": pa.float64(), "bool": pa.bool_()}
    meta = {b"sonar_avoid_store_version": str(STORE_VERSION).encode()}
    return pa.schema([pa.field(n, types[t]) for n, t in COLUMNS], metadata=meta)


class ResultsStore:
    def __init__(self, path, flush_every=20, flush_s=10.0):
        self.path = path
        self.flush_every = flush_every
        self.flush_s = flush_s
        self._pending = []
        self._held = set()
        self._last_flush = time.monotonic()
        self._parts = 0
        self._open()

    # -- opening ----------------------------------------------------------------------------
    def _open(self):
        if os.path.exists(self.path) and not os.path.isdir(self.path):
            raise StoreError("store %s is a file, not a Parquet store directory (give a new path)" % self.path)
        meta = os.path.join(self.path, META_FILE)
        if os.path.isdir(self.path) and os.listdir(self.path):
            self._check_meta(meta)
            self._held = set(self._read_column("flight_id"))
            return
        try:
            os.makedirs(self.path, exist_ok=True)
            with open(meta, "w") as f:
                json.dump({"store_version": STORE_VERSION, "columns": list(COLUMN_NAMES)}, f)
        except OSError as e:
            raise StoreError("cannot create store %s: %s" % (self.path, e.strerror or e))

    def _check_meta(self, meta):
        try:
            with open(meta) as f:
                m = json.load(f)
        except FileNotFoundError:
            raise StoreError("%s is not a results store (no %s): give a new path" % (self.path, META_FILE))
        except (OSError, ValueError) as e:
            raise StoreError("store %s: unreadable %s (%s)" % (self.path, META_FILE, e))
        if m.get("store_version") != STORE_VERSION:
            raise StoreError("store %s was written in store format %r; this version writes format %d: "
                             "use a new store" % (self.path, m.get("store_version"), STORE_VERSION))
        if list(m.get("columns", ())) != list(COLUMN_NAMES):
            have, want = set(m.get("columns", ())), set(COLUMN_NAMES)
            raise StoreError("store %s has other columns (missing %s; extra %s): use a new store"
                             % (self.path, sorted(want - have) or "none", sorted(have - want) or "none"))

    def _part_files(self):
        return sorted(os.path.join(self.path, n) for n in os.listdir(self.path)
                      if n.endswith(".parquet") and not n.startswith((".", "_")))

    def _read_column(self, name):
        import pyarrow.parquet as pq
        out = []
        for p in self._part_files():
            try:
                t = pq.read_table(p, columns=[name])
            except Exception as e:   # pyarrow raises several types for a damaged file
                raise StoreError("store %s: cannot read part %s (%s)" % (self.path, os.path.basename(p), e))
            out.extend(t.column(name).to_pylist())
        return out

    # -- reading ----------------------------------------------------------------------------
    def keys(self):
        return set(self._held) | {r["flight_id"] for r in self._pending}

    def rows(self):
        """Every stored row (and the pending ones) as dicts, in store order."""
        import pyarrow.parquet as pq
        out = []
        for p in self._part_files():
            t = pq.read_table(p)
            if t.schema.metadata.get(b"sonar_avoid_store_version") != str(STORE_VERSION).encode():
                raise StoreError("store %s: part %s has another store format" % (self.path, os.path.basename(p)))
            out.extend(t.to_pylist())
        return out + list(self._pending)

    # -- writing ----------------------------------------------------------------------------
    def append(self, row):
        """Buffer one row; a row whose flight_id is already held is dropped (a flight re-run
        after a worker died is stored once). Returns whether it was new."""
        missing = [n for n in COLUMN_NAMES if n not in row]
        if missing:
            raise StoreError("row for flight %s lacks columns %s" % (row.get("flight_id"), missing))
        if row["flight_id"] in self._held or any(r["flight_id"] == row["flight_id"] for r in self._pending):
            return False
        self._pending.append({n: row[n] for n in COLUMN_NAMES})
        if len(self._pending) >= self.flush_every or time.monotonic() - self._last_flush >= self.flush_s:
            self.flush()
        return True

    def flush(self):
        if not self._pending:
            return
        import pyarrow as pa
        import pyarrow.parquet as pq
        table = pa.Table.from_pylist(self._pending, schema=_arrow_schema())
        self._parts += 1
        name = "part-%d-%d-%04d.parquet" % (int(time.time() * 1000), os.getpid(), self._parts)
        tmp = os.path.join(self.path, "." + name + ".tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, os.path.join(self.path, name))
        self._held.update(r["flight_id"] for r in self._pending)
        self._pending = []
        self._last_flush = time.monotonic()

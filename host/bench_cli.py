"""The campaign options of ``python -m host bench``: executors, sweeps, the results store and
its report. host/cli.py adds them to the bench parser and calls ``campaign_options``."""
import sys

from host.campaign import (CampaignError, TUNING_SEED_LIMIT, parse_fault_list, parse_presets, parse_speeds,
                           parse_sweep)
from host.executors import EXECUTORS


def add_campaign_arguments(p):
    p.add_argument("--executor", default="local", choices=EXECUTORS,
                   help="where the flights run: 'local' processes (default) or 'dask' (a LocalCluster of "
                        "--workers processes, or the cluster at --scheduler)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="Dask scheduler to run on, e.g. tcp://127.0.0.1:8786 (default: none, a LocalCluster)")
    p.add_argument("--sweep", action="append", metavar="GROUP.NAME=V1,V2,...",
                   help="fly every value of this board setting (repeatable: the cartesian product; default none)")
    p.add_argument("--speeds", metavar="V1,V2,...",
                   help="fly each of these cruise speeds, m/s (default: --speed-mps alone)")
    p.add_argument("--presets", metavar="P1,P2,...",
                   help="fly each of these presets, e.g. project,thesis (default: --preset alone)")
    p.add_argument("--faults", metavar="all|K1,K2,...",
                   help="also fly each fault (host.faults: a kind with its default timing, or "
                        "KIND[:ARGS]@START_S[+DURATION_S]) on the same worlds, and report the fault table "
                        "(default none)")
    p.add_argument("--store", metavar="DIR",
                   help="append one row per flight to this Parquet store; a rerun skips the flights it holds "
                        "(default: none)")
    p.add_argument("--report", metavar="STORE",
                   help="fly nothing: print the summary tables of a results store (Wilson 95%% intervals; default none)")
    p.add_argument("--plots", metavar="DIR",
                   help="with --report: also write PNG plots of success against passage width and speed (default none)")


def campaign_options(a, speed_check):
    """{"speeds", "presets", "sweeps", "executor", "scheduler", "store"} from the parsed options;
    ValueError (one line) on bad input."""
    try:
        sweeps = [parse_sweep(s) for s in a.sweep or ()]
        speeds = parse_speeds(a.speeds, speed_check) if a.speeds else None
        presets = parse_presets(a.presets) if a.presets else None
        faults = parse_fault_list(a.faults) if a.faults else []
    except CampaignError as e:
        raise ValueError(str(e))
    _check_pin_faults(faults, a.target)
    if a.scheduler and a.executor != "dask":
        raise ValueError("--scheduler needs --executor dask")
    if a.plots and not a.report:
        raise ValueError("--plots goes with --report STORE")
    store = None
    if a.store:
        from host.results_store import ResultsStore, StoreError
        try:
            store = ResultsStore(a.store)
        except StoreError as e:
            raise ValueError(str(e))
    return {"speeds": speeds, "presets": presets, "sweeps": sweeps, "executor": a.executor,
            "scheduler": a.scheduler, "store": store, "faults": faults}


def _check_pin_faults(faults, target):
    """Electrical fault kinds (host.faults.PIN_KINDS) need a target that models the pins."""
    from host.faults import PIN_KINDS
    from host.targets import TargetError, target_class
    pin = [f for f in faults if f.split("@")[0].split(":")[0] in PIN_KINDS]
    if not pin:
        return
    try:
        ok = target_class(target).pin_faults
    except TargetError:
        return       # an unknown target is named when the flights start
    if not ok:
        raise ValueError("--faults %s act at a board's pins: only a target that models them takes them "
                         "(--target micropython-flight or avr-flight)" % ",".join(pin))


def tuning_note(seed):
    if seed < TUNING_SEED_LIMIT:
        sys.stderr.write("note: seeds below %d are tuning seeds: choose settings on them, and report figures "
                         "from seeds >= %d (--seed %d)\n" % (TUNING_SEED_LIMIT, TUNING_SEED_LIMIT, TUNING_SEED_LIMIT))


def cmd_report(a):
    """--report STORE [--plots DIR]: returns (text, [png paths]); ValueError on a bad store."""
    import os
    from host.campaign_report import format_report, write_plots
    from host.results_store import ResultsStore, StoreError
    if not os.path.isdir(a.report):
        raise ValueError("--report %s: no such results store" % a.report)
    try:
        rows = ResultsStore(a.report).rows()
    except StoreError as e:
        raise ValueError(str(e))
    if not rows:
        raise ValueError("--report %s: the store holds no flights yet" % a.report)
    pngs = write_plots(rows, a.plots) if a.plots else []
    return format_report(rows, a.report), pngs

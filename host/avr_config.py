"""The settings the Arduino firmware was compiled with (firmware/arduino/src/params_gen.h), for the
targets that run it (host.target_avr, host.target_avr_flight). Imports nothing of host.targets, so
that one target plugin never reaches another through it."""
import json
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def compiled_config():
    """(preset, overrides) the firmware's params_gen.h was generated with."""
    path = os.path.join(ROOT, "firmware", "arduino", "src", "params_gen.h")
    with open(path) as f:
        for line in f:
            if line.startswith("// CONFIG "):
                c = json.loads(line[len("// CONFIG "):])
                return c.get("preset"), c.get("overrides") or {}
    return None, {}


def compiled_settings_problem(target_name, overrides):
    """None if ``overrides`` give the settings the firmware was built with, else the one-line
    reason to refuse them (settings are compiled in: never ignore them silently)."""
    from shared_algos.params import Config
    preset, built_over = compiled_config()
    try:
        want = Config(overrides or {}).as_dict()
        have = (Config(built_over, preset=preset) if preset else Config(built_over)).as_dict()
    except ValueError as e:
        return "%s: %s" % (target_name, e)
    diff = sorted(k for k in want if want[k] != have.get(k))
    if not diff:
        return None
    return ("%s runs the firmware built with its compiled configuration; these settings "
            "differ: %s (build the firmware for them: `python tools/gen_params_cpp.py` and "
            "`python tools/gen_tables_cpp.py` with the same --preset/--set options, then "
            "`make avr-build`; or use --target inprocess)"
            % (target_name, ", ".join("%s=%r" % (k, want[k]) for k in diff)))

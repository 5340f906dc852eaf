"""Cycle benchmark of the Arduino Mega 2560 port on the simulated ATmega2560 (simavr, 16 MHz).

    python tools/avr_bench.py [--json out/avr-bench.json] [--no-hil]     (make avr-bench)

Runs build/avr/bench.elf (optimised port) and bench_literal.elf (shared_algos/literal.py: the
thesis's mapping and VFH as its text describes them, in floats, every step) on two inputs made from
shared_algos (tools/gen_bench_inputs_cpp.py): ``typical`` (the heaviest map of a closed-loop
flight of the thesis world, far from its geofence) and ``worst`` (every cell occupied, all 11
sonars echoing, the vehicle in a fence corner). Each stage runs between two GPIOR0 writes with
interrupts off; simavr stamps them with the exact cycle. The fence paint is also timed with the
vehicle boxed in (a box narrower than a cell: the most cells it ever paints).
Memory: static SRAM (.data + .bss) and flash (.text + .data) of the deployable HIL firmware
(hil.elf / hil_literal.elf) from avr-size, and the stack high-water mark of the benchmark run
(stack painted with 0xC5 before main, scanned after the worst-case step).
Also the serial HIL loop: SENSOR/COMMAND frames over the simulated UART at 115200 baud.
Exits 1 when a build's COMMAND disagrees with its Python reference (host.command_check: the
optimised build bit-exact with shared_algos, the literal within its stated tolerance of
shared_algos.literal).
"""
import json
import os
import re
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

from avrsim import sim  # noqa: E402
from avrsim.sim import symbol  # noqa: E402,F401  (re-exported: the ELF symbol lookup lives in avrsim)
from host import literal_cost  # noqa: E402
from host.command_check import command_differences, command_from_hex  # noqa: E402

F_CPU_HZ = 16000000
STAGES = ("ahrs", "local_grid", "global_grid", "fence", "vfh", "full_step")
SETS = {"typical": 1, "worst": 2}
THESIS_S = {"mapping": 0.093, "vfh": 0.223}   # thesis table 5.2, per step on this chip
TARGETS_MS = {"mapping": 2.0, "vfh": 2.0, "full_step": 5.0}
TARGET_SRAM_BYTES = 3072
BAUD = 115200


def ms(cycles):
    return round(cycles * 1000.0 / F_CPU_HZ, 3)


def avr_size(elf):
    out = subprocess.run(["avr-size", "-A", elf], stdout=subprocess.PIPE, text=True, check=True).stdout
    sec = {}
    for line in out.splitlines():
        p = line.split()
        if len(p) >= 2 and p[0].startswith(".") and p[1].isdigit():
            sec[p[0]] = int(p[1])
    return {"sram_bytes": sec.get(".data", 0) + sec.get(".bss", 0),
            "flash_bytes": sec.get(".text", 0) + sec.get(".data", 0)}


def run_bench(elf):
    out, marks, _err = sim.run_file(elf, b"", cycles=400000000, timeout_s=600)
    text = out.decode("ascii", "replace")
    at = {}
    for v, c in marks:
        at.setdefault(v, c)
    if 200 not in at or 201 not in at:
        raise sim.SimError("benchmark %s wrote no calibration marks:\n%s" % (elf, text))
    overhead = at[201] - at[200]    # the second mark's own cost (ldi + out)
    res = {}
    for name, s in SETS.items():
        stages = {}
        for k, st in enumerate(STAGES):
            a, b = at.get(20 * s + 2 * k + 1), at.get(20 * s + 2 * k + 2)
            if a is None or b is None:
                raise sim.SimError("benchmark %s: marks of %s/%s missing:\n%s" % (elf, name, st, text))
            c = b - a - overhead
            stages[st] = {"cycles": c, "ms": ms(c)}
        m = re.search(r"^%s command ([0-9a-f]+)$" % name, text, re.M)
        if m is None:
            raise sim.SimError("benchmark %s printed no %s COMMAND:\n%s" % (elf, name, text))
        fp = re.search(r"^%s fence painted (\d+)" % name, text, re.M)
        res[name] = {"stages": stages, "command_hex": m.group(1),
                     "fence_painted_cells": int(fp.group(1)) if fp else None}
    # the fence with the vehicle boxed in (its most cells), on the worst input's grid
    if 61 in at and 62 in at:
        c = at[62] - at[61] - overhead
        fp = re.search(r"^boxed fence painted (\d+)", text, re.M)
        res["fence_boxed"] = {"cycles": c, "ms": ms(c), "painted_cells": int(fp.group(1)) if fp else None}
    res["unit_costs_cycles"] = dict((n, at[211 + 2 * j] - at[210 + 2 * j] - overhead)
                                    for j, n in enumerate(literal_cost.UNIT_NAMES) if 210 + 2 * j in at)
    st = re.search(r"^stack (\d+)", text, re.M)
    res["stack_bytes"] = int(st.group(1)) if st else None
    res["overhead_cycles"] = overhead
    return res


def hil_loop(frames=60):
    """Lockstep SENSOR -> COMMAND over the pty at 115200 baud. The harness logs the simulated cycle
    of every byte the firmware sends and of its GPIOR0 mark when a SENSOR frame is complete; the
    loop is the frame's wire time in, the board's reaction (frame complete -> first reply byte on
    the wire) and the COMMAND's wire time out, i.e. what a host that answers at once would get."""
    import time
    from shared_algos import protocol as P
    from host.record import record_flight
    import serial
    recorded, _ep, _m = record_flight("thesis", max_steps=frames + 5)
    base = os.path.join(sim.BUILD, "simavr", "hil-%d" % os.getpid())
    err = open(base + ".err", "w")
    proc = subprocess.Popen([sim.HARNESS, "--pty", "--uart-log", base + ".uart", "--marks", base + ".marks",
                             "--stack-from", str(symbol(sim.elf("hil"), "_end")), sim.elf("hil")],
                            stdout=subprocess.PIPE, stderr=err, text=True)
    port = None
    for _ in range(20):
        line = proc.stdout.readline()
        if line.startswith("PTY "):
            port = line[4:].strip()
            break
    if port is None:
        proc.kill()
        raise sim.SimError("simavr harness did not open a pty")
    ser = serial.Serial(port, BAUD, timeout=2.0)
    dec = P.Decoder(accept=(P.MSG_HELLO, P.MSG_COMMAND, P.MSG_TIMING), buffer_len=1 << 14)
    sizes_in = []
    cmd_bytes = P.PAYLOAD_LEN[P.MSG_COMMAND] + P.OVERHEAD
    timing = []
    try:
        ser.write(P.frame(P.MSG_PING, 0, b"\0\0\0\0"))
        time.sleep(0.3)
        dec.feed(ser.read(ser.in_waiting))
        while dec.poll():
            pass
        for f, _now in recorded[:frames]:
            sizes_in.append(len(f))
            ser.write(f)
            t_end = time.monotonic() + 2.0
            got = False
            while not got and time.monotonic() < t_end:
                dec.feed(ser.read(max(1, ser.in_waiting)))
                while True:
                    fr = dec.poll()
                    if fr is None:
                        break
                    if fr[0] == P.MSG_COMMAND:
                        got = True
                    elif fr[0] == P.MSG_TIMING:
                        timing.append(P.unpack_payload(P.MSG_TIMING, fr[2]).stage[5])
            time.sleep(0.02)   # a TIMING frame may follow the COMMAND: keep exchanges apart
    finally:
        ser.close()
        proc.wait(10)
        proc.stdout.close()
        err.close()
    with open(base + ".err") as fh:
        st = re.search(r"^STACK (\d+)", fh.read(), re.M)
    stack = int(st.group(1)) if st else None
    tx = []
    with open(base + ".uart") as fh:
        for line in fh:
            p = line.split()
            if p[0] == "TX":
                tx.append(int(p[1]))
    with open(base + ".marks") as fh:
        marks = [c for v, c in sim.parse_marks(fh.read()) if v == 1]
    for ext in (".uart", ".marks", ".err"):
        os.remove(base + ext)
    byte_cycles = F_CPU_HZ * 10.0 / BAUD                 # 8N1: 10 bits a byte
    react = []
    ti = 0
    for m in marks:
        while ti < len(tx) and tx[ti] < m:
            ti += 1
        if ti < len(tx):
            react.append(tx[ti] - m)                     # frame complete -> first reply byte
    n_in = sizes_in[0]
    rx_c = n_in * byte_cycles
    tx_c = cmd_bytes * byte_cycles
    loops = [rx_c + r + tx_c for r in react]
    mean = lambda v: sum(v) / len(v)  # noqa: E731
    worst = max(loops)
    return {
        "baud": BAUD, "frames": len(react),
        "sensor_frame_bytes": n_in, "command_frame_bytes": cmd_bytes,
        "timing_frame_bytes": P.PAYLOAD_LEN[P.MSG_TIMING] + P.OVERHEAD,
        "rx_ms": ms(rx_c), "tx_ms": ms(tx_c),
        "reaction_ms_mean": ms(mean(react)), "reaction_ms_max": ms(max(react)),
        "full_step_ms_from_timing_frames": [ms(c) for c in timing],
        "lockstep_loop_ms_mean": ms(mean(loops)), "lockstep_loop_ms_max": ms(worst),
        "loop_rate_hz": round(F_CPU_HZ / mean(loops), 1), "loop_rate_hz_min": round(F_CPU_HZ / worst, 1),
        "link_bound_rate_hz": round(F_CPU_HZ / (rx_c + tx_c), 1),
        "host_control_rate_hz": 20.0, "stack_bytes": stack,
        "margin_at_20hz_pct": round(100.0 * (1.0 - (worst / F_CPU_HZ) * 20.0), 1),
    }


def table(report):
    L = []
    w = L.append
    w("AVR benchmark: ATmega2560 at 16 MHz in simavr (cycle-exact), %s" % report["inputs_note"])
    for name in SETS:
        w("")
        w("input: %s  (%s)" % (name, report["inputs"].get(name, {})))
        w("%-12s %14s %10s %14s %10s %9s" % ("stage", "literal cyc", "ms", "optimised cyc", "ms", "ratio"))
        for st in STAGES:
            a = report["literal"]["inputs"][name]["stages"][st]
            b = report["optimized"]["inputs"][name]["stages"][st]
            w("%-12s %14d %10.3f %14d %10.3f %8.1fx" % (st, a["cycles"], a["ms"], b["cycles"], b["ms"],
                                                       a["cycles"] / max(1, b["cycles"])))
        fp = report["optimized"]["inputs"][name].get("fence_painted_cells")
        w("%-12s fence painted %s cells (%s)" % ("", fp, "far from the fence" if name == "typical"
                                                   else "vehicle in a fence corner"))
        c = report["comparison"][name]
        w("%-12s %14s %10.3f %14s %10.3f   thesis %.0f ms (target <= %.0f ms)" % (
            "mapping", "", c["mapping_literal_ms"], "", c["mapping_optimized_ms"], THESIS_S["mapping"] * 1000,
            TARGETS_MS["mapping"]))
        w("%-12s %14s %10.3f %14s %10.3f   thesis %.0f ms (target <= %.0f ms)" % (
            "vfh", "", c["vfh_literal_ms"], "", c["vfh_optimized_ms"], THESIS_S["vfh"] * 1000, TARGETS_MS["vfh"]))
        w("speed-up vs thesis: mapping %.0fx, VFH %.0fx; optimised full step %.3f ms (target <= 5 ms)%s" % (
            c["mapping_speedup_vs_thesis"], c["vfh_speedup_vs_thesis"], c["full_step_optimized_ms"],
            ""))
        for impl in ("optimized", "literal"):
            chk = report[impl]["inputs"][name]["command_check"]
            w("%-9s COMMAND against %s: %s" % (impl, chk["reference"], "agrees" if not chk["differences"]
                                                else "DIFFERS (%s)" % ", ".join(chk["differences"])))
    lm = report.get("literal_model")
    if lm:
        w("")
        w("literal build, predicted from its float operations x unit costs (host.literal_cost; %s as "
          "quoted, the rest measured here: %s)" % (", ".join(lm["quoted"]), ", ".join(
              "%s %d" % (k, v) for k, v in sorted(lm["unit_costs_cycles"].items()))))
        stale = sorted(k for k, v in report["literal"]["unit_costs_cycles"].items()
                       if literal_cost.MEASURED_CYCLES.get(k) != v)
        if stale:
            w("  note: host.literal_cost.MEASURED_CYCLES (make hil-bench's model) differs here for %s"
              % ", ".join(stale))
        for name in SETS:
            w("  %-8s %s" % (name, "   ".join("%s %d predicted, %d measured (%+.1f %%)" % (
                st, r["predicted_cycles"], r["measured_cycles"], r["error_pct"]) for st, r in lm[name].items())))
    fb = report["optimized"].get("fence_boxed")
    if fb:
        w("")
        w("fence paint, vehicle boxed in (%s cells painted): %d cycles (%.3f ms)" % (
            fb["painted_cells"], fb["cycles"], fb["ms"]))
    w("")
    for impl in ("literal", "optimized"):
        r = report[impl]
        w("%-9s sram %5d B (.data+.bss, target <= %d)  flash %6d B  stack high-water %s B%s" % (
            impl, r["sram_bytes"], TARGET_SRAM_BYTES, r["flash_bytes"], r["stack_bytes"],
            "  (bench %s B, HIL loop %s B)" % (r["stack_bytes_bench"], r["stack_bytes_hil_loop"])
            if "stack_bytes_hil_loop" in r else ""))
    h = report.get("hil_loop")
    if h:
        w("")
        w("HIL loop on avr-sim at %d baud: SENSOR %d B in, COMMAND %d B out (+ TIMING %d B every 10th step)" % (
            h["baud"], h["sensor_frame_bytes"], h["command_frame_bytes"], h["timing_frame_bytes"]))
        w("  per step: rx %.2f ms + board reaction %.2f ms (max %.2f) + tx %.2f ms = %.2f ms (max %.2f): "
          "%.1f Hz lockstep (min %.1f; the link alone allows %.1f Hz); margin at the host's 20 Hz: %.1f %%" % (
              h["rx_ms"], h["reaction_ms_mean"], h["reaction_ms_max"], h["tx_ms"],
              h["lockstep_loop_ms_mean"], h["lockstep_loop_ms_max"], h["loop_rate_hz"], h["loop_rate_hz_min"],
              h["link_bound_rate_hz"], h["margin_at_20hz_pct"]))
    return "\n".join(L)


def main(argv):
    out = os.path.join(ROOT, "out", "avr-bench.json")
    if "--json" in argv:
        out = argv[argv.index("--json") + 1]
    sim.build(("bench", "hil"))
    inputs_json = os.path.join(sim.AVR_BUILD, "gen", "bench_inputs_gen.json")
    with open(inputs_json) as f:
        inputs = json.load(f)
    report = {"f_cpu_hz": F_CPU_HZ, "simulator": "simavr (cycle-exact), avrsim/avr_harness",
              "inputs_note": "inputs from shared_algos + a closed-loop flight of the thesis world",
              "inputs": inputs, "thesis_s": THESIS_S, "targets_ms": TARGETS_MS,
              "target_sram_bytes": TARGET_SRAM_BYTES}
    for impl, bench_elf, hil_elf in (("literal", "bench_literal", "hil_literal"), ("optimized", "bench", "hil")):
        r = run_bench(sim.elf(bench_elf))
        size = avr_size(sim.elf(hil_elf))
        report[impl] = {
            # the JSON shape of the issue: stages of the typical input, memory figures
            "stages": r["typical"]["stages"],
            "sram_bytes": size["sram_bytes"], "flash_bytes": size["flash_bytes"],
            "stack_bytes": r["stack_bytes"],
            "inputs": {k: r[k] for k in SETS},
            "firmware": hil_elf + ".elf", "mark_overhead_cycles": r["overhead_cycles"],
            "unit_costs_cycles": r["unit_costs_cycles"],
        }
        if "fence_boxed" in r:
            report[impl]["fence_boxed"] = r["fence_boxed"]
    failures = check_commands(report, inputs)
    report["literal_model"] = literal_model(report, inputs)
    comp = {}
    for name in SETS:
        L = report["literal"]["inputs"][name]["stages"]
        O = report["optimized"]["inputs"][name]["stages"]
        map_l = L["local_grid"]["ms"] + L["global_grid"]["ms"]
        map_o = O["local_grid"]["ms"] + O["global_grid"]["ms"]
        comp[name] = {
            "mapping_literal_ms": round(map_l, 3), "mapping_optimized_ms": round(map_o, 3),
            "vfh_literal_ms": L["vfh"]["ms"], "vfh_optimized_ms": O["vfh"]["ms"],
            "full_step_literal_ms": L["full_step"]["ms"], "full_step_optimized_ms": O["full_step"]["ms"],
            "mapping_ratio": round(map_l / map_o, 1), "vfh_ratio": round(L["vfh"]["ms"] / O["vfh"]["ms"], 1),
            "mapping_speedup_vs_thesis": round(THESIS_S["mapping"] * 1000 / map_o, 1),
            "vfh_speedup_vs_thesis": round(THESIS_S["vfh"] * 1000 / O["vfh"]["ms"], 1),
            "targets_met": map_o <= TARGETS_MS["mapping"] and O["vfh"]["ms"] <= TARGETS_MS["vfh"]
            and O["full_step"]["ms"] <= TARGETS_MS["full_step"],
        }
    comp["sram_target_met"] = report["optimized"]["sram_bytes"] <= TARGET_SRAM_BYTES
    report["comparison"] = comp
    report["ratios"] = {st: round(report["literal"]["stages"][st]["cycles"] /
                                  max(1, report["optimized"]["stages"][st]["cycles"]), 1) for st in STAGES}
    if "--no-hil" not in argv:
        report["hil_loop"] = hil_loop()
        hs = report["hil_loop"].get("stack_bytes")
        o = report["optimized"]
        o["stack_bytes_bench"] = o["stack_bytes"]
        o["stack_bytes_hil_loop"] = hs
        if hs is not None and (o["stack_bytes"] is None or hs > o["stack_bytes"]):
            o["stack_bytes"] = hs
    d = os.path.dirname(out)
    if d and not os.path.isdir(d):
        os.makedirs(d)
    with open(out, "w") as f:
        json.dump(report, f, indent=1)
        f.write("\n")
    print(table(report))
    print("\nwrote %s" % os.path.relpath(out, ROOT))
    if failures:
        print("FAILED: %s" % "; ".join(failures))
        return 1
    return 0


def literal_model(report, inputs):
    """The literal stages' cycles predicted from their float operations (host.literal_cost) beside
    the measured ones, per input."""
    from shared_algos.params import Config
    cfg = Config()
    unit = literal_cost.costs(report["literal"]["unit_costs_cycles"])
    out = {"unit_costs_cycles": unit, "quoted": sorted(literal_cost.QUOTED_CYCLES)}
    for name in SETS:
        info = inputs[name]
        ops = {"local_grid": literal_cost.local_grid_ops(info["literal_samples"], info["literal_marked"]),
               "global_grid": literal_cost.global_grid_ops(info["literal_box_cells"]),
               "vfh": literal_cost.vfh_ops(cfg.global_grid.size, cfg.vfh.sectors, 5)}
        row = {}
        for st, o in ops.items():
            pred = literal_cost.predict(o, unit)
            meas = report["literal"]["inputs"][name]["stages"][st]["cycles"]
            row[st] = {"predicted_cycles": pred, "measured_cycles": meas,
                       "error_pct": round(100.0 * (meas - pred) / pred, 1)}
        out[name] = row
    return out


def check_commands(report, inputs):
    """Each build's COMMAND on each input against its Python reference (host.command_check):
    the optimised one against shared_algos, the literal one against shared_algos.literal. Records
    ``command_check`` per input; returns the failures as sentences (empty: all agree)."""
    failures = []
    for impl, key, literal in (("optimized", "expect_command_hex", False),
                               ("literal", "expect_command_literal_hex", True)):
        ref = "shared_algos.literal" if literal else "shared_algos"
        for name in SETS:
            r = report[impl]["inputs"][name]
            diff = command_differences(command_from_hex(r["command_hex"]), command_from_hex(inputs[name][key]),
                                       literal)
            r["command_check"] = {"reference": ref, "differences": diff}
            if diff:
                failures.append("the %s build's COMMAND on the %s input differs from %s: %s"
                                % (impl, name, ref, ", ".join(diff)))
    return failures


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

// The MicroPython FLIGHT firmware (firmware/micropython main.py -> fwapp.flight) inside the
// MicroPython 1.27 VM (WebAssembly) under node, on the virtual board of host/pinboard.py: the
// peripheral models of host/periph.py at its pins, in virtual time.
// usage: node mphost/vm_flight.mjs        (then one JSON request per stdin line)
// Used by host/target_mpflight.py (the "micropython-flight" target).
//
// Requests: {"boot": {"settings": {...}, "config": {...}, "absent": [...], "seed": N}} first,
// then {"step": STIMULUS, "dt_us": N} (host/pinboard.py's docstring) or {"diag": 1}. Each is one
// runPython call (the VM's garbage collector runs between calls); the answer is one JSON line on
// stdout: the board's outputs, byte strings in hex, or {"error": "..."}. The VM's own text output
// (print, the firmware's log lines) goes to stderr.
import { loadMicroPython } from "@micropython/micropython-webassembly-pyscript/micropython.mjs";
import fs from "node:fs";
import path from "node:path";
import { fileURLToPath } from "node:url";

const ROOT = path.dirname(path.dirname(fileURLToPath(import.meta.url)));
const mp = await loadMicroPython({
  stdout: (s) => process.stderr.write(s + "\n"),
  stderr: (s) => process.stderr.write(s + "\n"),
});

function copyTree(src, dst) {
  try { mp.FS.mkdir(dst); } catch (e) { /* exists */ }
  for (const ent of fs.readdirSync(src, { withFileTypes: true })) {
    if (ent.name === "__pycache__" || ent.name.startsWith(".")) continue;
    const s = path.join(src, ent.name), d = dst + "/" + ent.name;
    if (ent.isDirectory()) copyTree(s, d);
    else if (ent.name.endsWith(".py")) mp.FS.writeFile(d, fs.readFileSync(s));
  }
}
try { mp.FS.mkdir("/lib"); } catch (e) { }
copyTree(path.join(ROOT, "firmware", "micropython"), "/lib/fw");
copyTree(path.join(ROOT, "shared_algos"), "/lib/shared_algos");
for (const m of ["periph.py", "pinboard.py"]) {
  mp.FS.writeFile("/lib/" + m, fs.readFileSync(path.join(ROOT, "host", m)));
}

mp.runPython(`
import sys, json, binascii
sys.path.insert(0, '/lib/fw/shim')
sys.path.insert(0, '/lib/fw')
sys.path.append('/lib')
import pinboard
_board = None


def _answer(out):
    with open('/out.json', 'w') as f:
        f.write(json.dumps(out))


def _request():
    global _board
    with open('/in.json') as f:
        req = json.load(f)
    if "boot" in req:
        b = req["boot"]
        _board = pinboard.PinBoard(settings=b.get("settings"), config=b.get("config"),
                                   absent=b.get("absent", ()), seed=b.get("seed", 1))
        app = _board.boot()
        _answer({"mode": app.mode, "errors": app.errors, "build_us": _board.build_us,
                 "t_us": _board.clock.now_us})
    elif "step" in req:
        o = _board.step(req["step"], req.get("dt_us", 50000))
        o["telem"] = binascii.hexlify(o["telem"]).decode()
        o["usb"] = binascii.hexlify(o["usb"]).decode()
        _answer(o)
    else:
        _answer(_board.diagnostics())
`);

function handle(line) {
  mp.FS.writeFile("/in.json", line);
  try {
    mp.runPython("_request()");
    process.stdout.write(mp.FS.readFile("/out.json", { encoding: "utf8" }) + "\n");
  } catch (e) {
    process.stdout.write(JSON.stringify({ error: String(e.message || e) }) + "\n");
  }
}

let pending = "";
process.stdin.on("data", (chunk) => {
  pending += chunk.toString("utf8");
  let nl;
  while ((nl = pending.indexOf("\n")) >= 0) {
    const line = pending.slice(0, nl);
    pending = pending.slice(nl + 1);
    if (line.trim()) handle(line);
  }
});
process.stdin.on("end", () => process.exit(0));
process.stderr.write("mpvm_flight: ready\n");

"""The run's picture (PNG): world, trajectory, sonar hits, final global grid, chosen directions,
pilot vs output PWM over time, and clearance over time. Also used by ``replay``.

Input is the step log (``steps.jsonl``: a header line, one line per step, an end line), so a
live run and a replay draw the same thing.
"""
import json
import math

import numpy as np

from shared_algos.sonar_layout import RANGE_INVALID, RANGE_NO_ECHO

GRID_CELL_M = 0.8   # thesis 3.2.3 (global_grid default cell)

MODE_COLOURS = {"passthrough": "tab:green", "steer": "tab:orange", "hover": "tab:red",
                "failsafe": "tab:purple", "lost": "black"}


class LogError(ValueError):
    pass


STEP_KEYS = ("t_s", "x_m", "y_m", "yaw_deg", "mode", "pilot_us", "out_us", "clearance_m")
HEADER_KEYS = ("world",)


def read_log(path):
    """steps.jsonl -> (header dict, list of step dicts, end dict or None, warnings). A last line
    cut short (a run killed mid-write) is left out with a warning; any other bad line is a
    LogError naming the file and the line."""
    header = None
    steps = []
    end = None
    warnings = []
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as e:
        raise LogError("step log %s: cannot read: %s" % (path, e.strerror or e))
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise LogError("step log %s: not UTF-8 text at byte %d: not a steps.jsonl written by sim" % (path, e.start))
    lines = text.split("\n")
    last = max((i for i, ln in enumerate(lines) if ln.strip()), default=-1)
    for i, line in enumerate(lines):
        line = line.strip()
        if not line:
            continue
        n = i + 1
        try:
            d = json.loads(line)
        except ValueError as e:
            if i == last and header is not None and not text.endswith("\n"):
                warnings.append("step log %s line %d is cut short (the run ended mid-write): left out" % (path, n))
                break
            raise LogError("step log %s line %d: not JSON (%s)" % (path, n, e))
        if not isinstance(d, dict):
            raise LogError("step log %s line %d: must be a JSON object" % (path, n))
        t = d.get("type")
        if t == "header":
            _need(d, HEADER_KEYS, path, n)
            from host.world import World, WorldError
            try:
                World(d["world"], source="%s line %d" % (path, n))
            except WorldError as e:
                raise LogError("step log %s" % e)
            header = d
        elif t == "end":
            end = d
        else:
            _need(d, STEP_KEYS, path, n)
            steps.append(d)
    if header is None:
        raise LogError("step log %s: no header line (is it a host sim steps.jsonl?)" % path)
    return header, steps, end, warnings


def _need(d, keys, path, n):
    for k in keys:
        if k not in d:
            raise LogError("step log %s line %d: no '%s' field (is it a host sim steps.jsonl?)" % (path, n, k))


def sonar_hits(header, steps):
    """Echo points (x, y) from fresh readings in the log, at the logged pose."""
    bearings = np.radians(header.get("sonar_bearing_deg", []))
    pts = []
    prev = None
    for s in steps:
        pose = prev or s   # readings of a step were taken at the pose before that step
        fresh = s.get("fresh", 0)
        rng = s.get("ranges_cm")
        if rng and fresh:
            yaw = math.radians(pose["yaw_deg"])
            for i, r in enumerate(rng):
                if fresh & (1 << i) and r not in (RANGE_NO_ECHO, RANGE_INVALID) and i < len(bearings):
                    a = yaw + bearings[i]
                    pts.append((pose["x_m"] + r / 100.0 * math.cos(a), pose["y_m"] + r / 100.0 * math.sin(a)))
        prev = s
    return np.array(pts).reshape(-1, 2)


def plot_log(path, png_path):
    """Draw the log at ``path`` into ``png_path``; returns the reader's warnings."""
    header, steps, end, warnings = read_log(path)
    plot_run(header, steps, end, png_path)
    return warnings


OBSTACLE_COLOUR = "dimgray"
ECHO_COLOUR = "lightcoral"
ARROW_COLOUR = "deepskyblue"   # the VFH's chosen direction: no track colour is blue
BOARD_TRACK_COLOUR = "navy"
GRID_CMAP = "Reds"
MIN_OBSTACLE_PX = 7            # px: a pole thinner than this is drawn as a disc of this diameter
END_MARKERS = {"goal": ("*", "gold"), "collision": ("X", "red")}


def _world_patches(ax, world):
    """Obstacles (grey, each at least MIN_OBSTACLE_PX wide), the bounds, the start and the goal."""
    import matplotlib.patches as mp
    small = []
    for ob in world["obstacles"]:
        if ob["kind"] == "circle":
            # plotted with x north up, y east right: (east, north)
            ax.add_patch(mp.Circle((ob["y_m"], ob["x_m"]), ob["radius_m"], color=OBSTACLE_COLOUR, zorder=5))
            small.append((ob["y_m"], ob["x_m"]))
        else:
            pts = [(p[1], p[0]) for p in ob["points_m"]]
            ax.add_patch(mp.Polygon(pts, closed=True, color=OBSTACLE_COLOUR, zorder=5))
    if small:
        # a disc of the legible minimum size under every circle: a 0.15 m pole is ~3 px at 90 dpi
        xy = np.array(small)
        ax.scatter(xy[:, 0], xy[:, 1], s=MIN_OBSTACLE_PX ** 2, c=OBSTACLE_COLOUR, marker="o",
                   linewidths=0, zorder=5)
    b = world["bounds_m"]
    ax.add_patch(mp.Rectangle((b["y_min"], b["x_min"]), b["y_max"] - b["y_min"], b["x_max"] - b["x_min"],
                              fill=False, ls=":", color="gray", lw=1.5, zorder=1))
    g = world["goal"]
    ax.add_patch(mp.Circle((g["y_m"], g["x_m"]), g["radius_m"], fill=False, color="blue", lw=1.5, zorder=6))
    st = world["start"]
    ax.plot([st["y_m"]], [st["x_m"]], "^", color="blue", ms=9, zorder=7)


def _legend_handles(world, grid, end_reason, no_grid_why):
    """One entry per thing drawn on the map, every track colour included."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    dot = lambda colour, label, ms=7, marker="o": Line2D([], [], ls="", marker=marker, ms=ms, color=colour,
                                                         label=label)
    h = [Patch(color=OBSTACLE_COLOUR, label="obstacle (poles drawn at least %d px wide)" % MIN_OBSTACLE_PX),
         dot("blue", "start", 9, "^"),
         Line2D([], [], ls="", marker="o", ms=11, mfc="none", mec="blue", mew=1.5, label="goal circle")]
    marker, colour = END_MARKERS.get(end_reason, ("s", "black"))
    h.append(dot(colour, "end (%s)" % (end_reason or "?"), 11, marker))
    h += [dot(col, "true track: %s" % ("reply lost" if mode == "lost" else mode), 6)
          for mode, col in MODE_COLOURS.items()]
    h.append(Line2D([], [], ls="-", color=ARROW_COLOUR, lw=2, marker=">", ms=6,
                    label="VFH direction (every 1 s while steering)"))
    h.append(Line2D([], [], ls="--", color=BOARD_TRACK_COLOUR, lw=1, label="board's position (dead reckoning)"))
    h.append(dot(ECHO_COLOUR, "sonar echo", 4))
    h.append(Line2D([], [], ls=":", color="gray", lw=1.5, label="world bounds (the geofence)"))
    if grid:
        h.append(Patch(color="indianred", alpha=0.8, label="board's global grid, darker = more certain"))
        h.append(Line2D([], [], ls="--", color="red", lw=1,
                        label="grid extent (%d x %d cells of %g m, at the end)"
                              % (grid["size"], grid["size"], grid.get("cell_m", GRID_CELL_M))))
    else:
        h.append(Patch(color="none", label="no global grid: %s" % no_grid_why))
    return h


def _answers_requests(name):
    """Target.answers_requests of a log's target (True when it is unknown here)."""
    from host.targets import TargetError, target_class
    try:
        return target_class(name).answers_requests
    except (TargetError, TypeError):
        return True


def _no_grid_why(header, metrics):
    if header.get("target") == "pilot":
        return "the pilot target has no board"
    if not _answers_requests(header.get("target")):
        return "a FLIGHT board answers no REQUEST (no protocol link)"
    for w in metrics.get("warnings") or ():
        if w.startswith("after the flight"):
            return "the board's GRID reply was lost (%s)" % ("noisy link" if "answer" in w else w)
    if metrics.get("end_reason") in ("target_timeout", "target_error"):
        return "the target failed (%s)" % metrics.get("end_reason")
    return "the board sent none"


def plot_run(header, steps, end, png_path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    world = header["world"]
    metrics = (end or {}).get("metrics", {})
    grid = (end or {}).get("grid")
    radius_m = header.get("vehicle_radius_m", 0.45)
    fig = plt.figure(figsize=(15, 10))
    gs = fig.add_gridspec(4, 3, width_ratios=(1.1, 0.4, 1.0))
    ax = fig.add_subplot(gs[:, 0])
    ax.set_aspect("equal")
    start = world["start"]
    if grid:
        n = grid["size"]
        cell = grid.get("cell_m", GRID_CELL_M)   # logs before protocol v2 had no cell size
        cert = np.array(grid["cert"], dtype=float).reshape(n, n)   # [row = north, col = east]
        x0 = start["x_m"] + grid["origin_n"] * cell
        y0 = start["y_m"] + grid["origin_e"] * cell
        masked = np.ma.masked_where(cert <= 0, cert)
        # vmin below 0: the least certain occupied cell is still clearly tinted
        ax.imshow(masked, origin="lower", cmap=GRID_CMAP, alpha=0.8, vmin=-4, vmax=15,
                  extent=(y0, y0 + n * cell, x0, x0 + n * cell), zorder=2)
        import matplotlib.patches as mp
        ax.add_patch(mp.Rectangle((y0, x0), n * cell, n * cell, fill=False, ec="red", ls="--", lw=1, zorder=2))
    _world_patches(ax, world)
    hits = sonar_hits(header, steps)
    if len(hits):
        ax.scatter(hits[:, 1], hits[:, 0], s=3, c=ECHO_COLOUR, alpha=0.6, zorder=3, linewidths=0)
    if steps:
        xs = np.array([s["x_m"] for s in steps])
        ys = np.array([s["y_m"] for s in steps])
        modes = [s["mode"] for s in steps]
        bx = np.array([s.get("board_x_cm", 0) for s in steps]) / 100.0 + start["x_m"]
        by = np.array([s.get("board_y_cm", 0) for s in steps]) / 100.0 + start["y_m"]
        ax.plot(by, bx, "--", color=BOARD_TRACK_COLOUR, lw=0.8, alpha=0.7, zorder=4)
        # common modes first, the rare ones (hover, failsafe, lost) on top and larger
        for z, (mode, col) in enumerate(MODE_COLOURS.items()):
            sel = np.array([m == mode for m in modes])
            if sel.any():
                ax.scatter(ys[sel], xs[sel], s=4 if z < 2 else 10, c=col, zorder=8 + z, linewidths=0)
        # chosen directions: an arrow every ~1 s while steering
        every = max(1, int(header.get("rate_hz", 20)))
        for i in range(0, len(steps), every):
            d = steps[i].get("direction_cdeg", 0xFFFF)
            if d != 0xFFFF and steps[i]["mode"] == "steer":
                a = math.radians(d / 100.0)
                ax.arrow(ys[i], xs[i], 1.2 * math.sin(a), 1.2 * math.cos(a), head_width=0.3, width=0.03, alpha=0.7,
                         color=ARROW_COLOUR, zorder=14, length_includes_head=True)
        marker, colour = END_MARKERS.get(metrics.get("end_reason"), ("s", "black"))
        ax.plot([ys[-1]], [xs[-1]], marker, color=colour, mec="black", ms=13, zorder=15)
    ax.set_xlabel("east y (m)")
    ax.set_ylabel("north x (m)")
    b = world["bounds_m"]
    ax.set_xlim(b["y_min"] - 1.0, b["y_max"] + 1.0)   # 1 m beyond the bounds: their line shows
    ax.set_ylim(b["x_min"] - 1.0, b["x_max"] + 1.0)
    # the legend stands in its own column: it covers nothing of the map
    lax = fig.add_subplot(gs[:, 1])
    lax.axis("off")
    lax.legend(handles=_legend_handles(world, grid, metrics.get("end_reason"), _no_grid_why(header, metrics)),
               loc="upper left", fontsize=8, frameon=False, borderaxespad=0.0)
    title = "%s on %s (%s, %.1f m/s)" % (world["name"], header.get("target"), header.get("profile"),
                                        header.get("speed_mps", 0))
    if metrics:
        title += "\nend: %s, goal %s\ncollisions %d, min clearance %s m, %.1f s" % (
            metrics.get("end_reason"), "reached" if metrics.get("reached_goal") else "NOT reached",
            metrics.get("collisions", 0), metrics.get("min_clearance_m"), metrics.get("flight_time_s", 0))
    ax.set_title(title, fontsize=10)
    t = np.array([s["t_s"] for s in steps]) if steps else np.zeros(0)
    for row, (ch, label) in enumerate(((1, "roll (ch2)"), (2, "pitch (ch3)"), (3, "yaw (ch4)"))):
        a2 = fig.add_subplot(gs[row, 2])
        if steps:
            a2.plot(t, [s["pilot_us"][ch] for s in steps], color="gray", lw=1, label="pilot in")
            a2.plot(t, [s["out_us"][ch] for s in steps], color="tab:blue", lw=1, label="board out")
            a2.legend(loc="upper right", fontsize=7)
        a2.set_ylabel("%s\nPWM (us)" % label, fontsize=8)
        a2.grid(alpha=0.3)
    a3 = fig.add_subplot(gs[3, 2])
    if steps:
        # the log holds the body's clearance; drawn from the centre, contact is at the body radius
        c = np.array([s["clearance_m"] + radius_m if s["clearance_m"] is not None else np.nan for s in steps])
        a3.plot(t, c, color="teal", lw=1, label="centre to nearest obstacle")
        a3.axhline(radius_m, color="red", lw=1, ls="--", label="body radius %.2f m (contact)" % radius_m)
        a3.set_ylim(0.0, max(1.5, min(8.0, np.nanmax(c) if np.isfinite(c).any() else 1.5)))
        a3.legend(loc="upper right", fontsize=7)
    a3.set_ylabel("clearance (m)")
    a3.set_xlabel("time (s)")
    a3.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(png_path, dpi=90, bbox_inches="tight", pad_inches=0.15)   # no label cut at the edge
    plt.close(fig)

"""The text tables (laid out like the paper's Figure 2) and the totals."""

import math


def summarise(runs):
    surv = sum(r["survival_s"] for r in runs)
    weighted = sum(r["mean_abs_offset_m"] * r["survival_s"] for r in runs)
    walls = [r["wall_s_per_60s"] for r in runs if r["survival_s"] >= 5]
    return {
        "runs": len(runs),
        "cumulative_survival_s": round(surv, 3),
        "cumulative_tiles": sum(r["tiles"] for r in runs),
        "distance_m": round(sum(r["distance_m"] for r in runs), 3),
        "out_of_lane_s": round(sum(r["out_of_lane_s"] for r in runs), 3),
        "mean_abs_offset_m": round(weighted / surv, 5) if surv > 0 else 0.0,
        "ended_early": sum(1 for r in runs if r["ended"] != "time"),
        "ended": {e: sum(1 for r in runs if r["ended"] == e) for e in sorted({r["ended"] for r in runs})},
        "wall_s": round(sum(r["wall_s"] for r in runs), 2),
        "wall_s_per_60s_mean": round(sum(walls) / len(walls), 2) if walls else None,
    }


def learned_note(r):
    """What ducklane's perception learned in run `r` (its report's `adaptation`): the pitch
    correction, beside where the camera model says it should settle when eval.py knows it, and
    the lane's width. Empty for runs without it."""
    a = ((r.get("controller_info") or {}).get("report") or {}).get("adaptation")
    if not a:
        return ""
    if a.get("pitch_correction_rad") is None:
        note = "; learned: pitch not followed"
    else:
        note = (f"; learned: pitch {math.degrees(a['pitch_correction_rad']):+.2f}° "
                f"({a['pitch_frames']} frames)")
    if "model_pitch_correction_deg" in r:
        model = r["model_pitch_correction_deg"]
        note += f", camera model {model:+.2f}°" if model is not None else ", camera model >±10°"
    return note + f", lane {a['lane_width_m'] * 100:.1f} cm"


def map_table(map_name, controller, runs, seconds, domain_rand, seed):
    out = []
    out.append(f"map {map_name} · controller {controller} · {len(runs)} run(s) × {seconds:g} s · "
               f"domain rand {'on' if domain_rand else 'off'} · seed {seed}")
    cells = [f"{r['survival_s']:.1f}/{r['tiles']}" for r in runs]
    width = max([10] + [len(c) for c in cells])
    head = f"{'Contestant':<14}" + "".join(f" | {'Round ' + str(r['run']):>{width}}" for r in runs)
    out.append(head + f" | {'Cumulative':>11}")
    s = summarise(runs)
    row = f"{controller:<14}" + "".join(f" | {c:>{width}}" for c in cells)
    out.append(row + f" | {str(s['cumulative_survival_s'].__round__(1)) + '/' + str(s['cumulative_tiles']):>11}")
    out.append("(time survived [s] / tiles traversed, cumulative over rounds, as in the paper's Figure 2)")
    out.append("")
    out.append(f"{'run':>3}  {'start':<28} {'survival':>8}  {'tiles':>5}  {'distance':>8}  "
               f"{'out of ln':>9}  {'mean |off|':>10}  {'wall/60s':>8}  ended")
    for r in runs:
        start = f"{r['start_kind']}/{r['start_direction']} {r['start_tile'][0]},{r['start_tile'][1]}"
        ended = r["ended"] + (f" ({r['out_cause']})" if r.get("out_cause") else "")
        out.append(f"{r['run']:>3}  {start:<28} {r['survival_s']:>7.1f}s  {r['tiles']:>5}  "
                   f"{r['distance_m']:>7.2f}m  {r['out_of_lane_s']:>8.2f}s  "
                   f"{r['mean_abs_offset_m'] * 100:>8.1f}cm  {r['wall_s_per_60s']:>7.1f}s  {ended}")
    out.append(f"total: {s['cumulative_survival_s']:.1f} s survived, {s['cumulative_tiles']} tiles, "
               f"{s['distance_m']:.1f} m, {s['out_of_lane_s']:.2f} s out of lane, "
               f"mean |offset| {s['mean_abs_offset_m'] * 100:.1f} cm, {s['ended_early']} ended early")
    return "\n".join(out)


def totals_table(per_map, controller):
    out = [f"{'map':<26} {'runs':>4}  {'survived/tiles':>15}  {'distance':>9}  {'out of ln':>9}  "
           f"{'mean |off|':>10}  {'early':>5}  ended"]
    all_runs = []
    for name, runs in per_map.items():
        s = summarise(runs)
        all_runs += runs
        out.append(_total_row(name, s))
    if len(per_map) > 1:
        out.append(_total_row("TOTAL", summarise(all_runs)))
    return f"controller {controller}\n" + "\n".join(out)


def _total_row(name, s):
    ended = ", ".join(f"{k} {v}" for k, v in s["ended"].items())
    return (f"{name:<26} {s['runs']:>4}  "
            f"{str(round(s['cumulative_survival_s'], 1)) + '/' + str(s['cumulative_tiles']):>15}  "
            f"{s['distance_m']:>8.1f}m  {s['out_of_lane_s']:>8.2f}s  "
            f"{s['mean_abs_offset_m'] * 100:>8.1f}cm  {s['ended_early']:>5}  {ended}")

"""Host check of scenario 4 (latest-frame): with the feeder at 30 Hz and the loop at 5 Hz, frames
must have been dropped and counted, and no frame may be older than one loop period when the loop
took it. The age at control (`frame_age`) adds that cycle's vision time, which in an emulated
guest on a loaded host can itself pass a period, so it is printed but not bounded here.
usage: latest-frame.check.py OUT_DIR (with report.json from the guest)."""

import json
import sys
from pathlib import Path

path = Path(sys.argv[1]) / "report.json"
if not path.is_file():
    print(f"HOST-CHECK FAIL: the guest sent no report.json (no {path})")
    sys.exit(1)
report = json.loads(path.read_text())
counters = report["counters"]
period_ns = 1e9 / report["rate_hz"]
age = report["stages"]["pickup_age"]
age_at_control = report["stages"]["frame_age"]
problems = []
if counters.get("frames_processed", 0) < 10:
    problems.append(f"only {counters.get('frames_processed')} frames processed")
# Frames the camera driver drained and threw away count as frames_dropped; frames v4l2loopback
# itself skipped (a reader more than two frames behind jumps to the newest) show up as gaps in
# the sequence numbers. Either way they were counted.
dropped = counters.get("frames_dropped", 0) + counters.get("sequence_gaps", 0)
if dropped <= 0:
    problems.append("no frame was counted as dropped although the feeder is 6x faster than the loop")
if age["count"] <= 0:
    problems.append("no frame age was measured")
if age["max_ns"] > period_ns:
    problems.append(
        f"a frame was {age['max_ns'] / 1e6:.1f} ms old when the loop took it, "
        f"more than one period ({period_ns / 1e6:.1f} ms)"
    )
print(
    f"latest-frame: processed {counters.get('frames_processed')}, dropped {counters.get('frames_dropped')}, "
    f"sequence gaps {counters.get('sequence_gaps')}, "
    f"frame age when taken p50 {age['p50_ns'] / 1e6:.1f} ms max {age['max_ns'] / 1e6:.1f} ms, "
    f"at control p50 {age_at_control['p50_ns'] / 1e6:.1f} ms max {age_at_control['max_ns'] / 1e6:.1f} ms, "
    f"period {period_ns / 1e6:.1f} ms"
)
for p in problems:
    print(f"HOST-CHECK FAIL: {p}")
sys.exit(1 if problems else 0)

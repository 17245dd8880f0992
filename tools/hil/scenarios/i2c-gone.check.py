"""Host check of scenario 3 (i2c-gone): the report says the run ended on an I2C fault after
counted retries. usage: i2c-gone.check.py OUT_DIR (with report.json from the guest)."""

import json
import sys
from pathlib import Path

path = Path(sys.argv[1]) / "report.json"
if not path.is_file():
    print(f"HOST-CHECK FAIL: the guest sent no report.json (no {path})")
    sys.exit(1)
report = json.loads(path.read_text())
counters = report["counters"]
problems = []
if report.get("exit_code") != 4:
    problems.append(f"exit_code is {report.get('exit_code')}, not 4 (hardware fault)")
if not report.get("fault"):
    problems.append("no fault recorded")
if counters.get("io_errors", 0) <= 0:
    problems.append(f"io_errors = {counters.get('io_errors')}: the failed transfers were not counted")
if counters.get("retries", 0) <= 0:
    problems.append(f"retries = {counters.get('retries')}: no retry was counted")
print(f"i2c-gone: fault {report.get('fault')}, io_errors {counters.get('io_errors')}, retries {counters.get('retries')}")
for p in problems:
    print(f"HOST-CHECK FAIL: {p}")
sys.exit(1 if problems else 0)

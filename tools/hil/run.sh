#!/usr/bin/env bash
# Boot the hardware-in-the-loop VM (built by tools/hil/build.sh) and run one scenario in it.
#
# usage: tools/hil/run.sh SCENARIO [TIMEOUT_S]
#   SCENARIO   a file tools/hil/scenarios/SCENARIO.sh (run in the guest); if
#              tools/hil/scenarios/SCENARIO.check.py exists it then checks, on the host, the files
#              the guest sent back.
#   TIMEOUT_S  hard limit for the whole VM run (default 120): qemu is killed after it.
#
# Prints the guest's console as it runs, saves it to $HIL_CACHE/out/SCENARIO/console.log
# (HIL_CACHE as for build.sh, default tools/hil/cache)
# with any files the guest sent, and exits 0 only if the guest reached its end marker with
# status 0 and the host check passed. qemu runs under TCG (this machine has no KVM), 2 vCPUs, 512 MB.
set -euo pipefail

here=$(cd "$(dirname "$0")" && pwd)
cache=${HIL_CACHE:-$here/cache}
scenario=${1:?usage: tools/hil/run.sh SCENARIO [TIMEOUT_S]}
timeout_s=${2:-120}
fail() { printf 'hil-run: %s: FAIL: %s\n' "$scenario" "$*" >&2; exit 1; }

[ -f "$here/scenarios/$scenario.sh" ] ||
  fail "no scenario tools/hil/scenarios/$scenario.sh ($(cd "$here/scenarios" && ls ./*.sh | sed 's|^\./||; s|\.sh$||' | tr '\n' ' '))"
[ -f "$cache/vmlinux" ] && [ -f "$cache/initramfs.cpio.gz" ] ||
  fail "the VM is not built: run tools/hil/build.sh first"
qemu=$(command -v qemu-system-x86_64) ||
  fail "qemu-system-x86_64 is not installed (apt-get install qemu-system-x86, or run tools/hil/build.sh)"

out=$cache/out/$scenario
rm -rf "$out"
mkdir -p "$out"
log=$out/console.log

t0=$(date +%s.%N)
set +e
# tb-size=64: TCG's translation cache in MiB (qemu's default, 1 GiB, would more than double its
# memory for nothing at this guest's size). -no-reboot: a guest reboot or panic ends qemu; stdin from /dev/null so CI (no terminal) and an
# interactive shell behave the same. /usr/bin/time records qemu's peak RSS.
/usr/bin/time -f '%M' -o "$out/qemu-maxrss-kib" \
  timeout --kill-after=5 "$timeout_s" \
  "$qemu" -accel tcg,thread=multi,tb-size=64 -smp 2 -m 512 \
  -nographic -no-reboot -nic none \
  -kernel "$cache/vmlinux" -initrd "$cache/initramfs.cpio.gz" \
  -append "console=ttyS0 quiet loglevel=4 panic=-1 hil.scenario=$scenario" \
  </dev/null 2>&1 | sed -u 's/\r$//' | tee "$log"
rcs=("${PIPESTATUS[@]}")
set -e
t1=$(date +%s.%N)
rc=${rcs[0]}
elapsed=$(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.1f", b - a }')
maxrss_kib=$(tail -n 1 "$out/qemu-maxrss-kib" 2>/dev/null || echo '?')

# Markers are matched anywhere in a line: firmware output may precede them without a newline.
if ! grep -q 'HIL-BEGIN scenario=' "$log"; then
  if [ "$rc" = 124 ] || [ "$rc" = 137 ]; then
    fail "the guest printed nothing within ${timeout_s} s (qemu killed): the kernel did not boot or the console is not on ttyS0"
  fi
  fail "qemu could not start or the guest did not boot (qemu exit status $rc); see $log"
fi
end=$(grep -a 'HIL-END scenario=' "$log" | tail -n 1 || true)
if [ -z "$end" ]; then
  [ "$rc" = 124 ] || [ "$rc" = 137 ] && fail "timed out after ${timeout_s} s; qemu was killed (log: $log)"
  fail "the guest stopped without its end marker (qemu exit status $rc; log: $log)"
fi
status=$(sed -n 's/.* status=\([0-9]*\).*/\1/p' <<<"$end")
boot_s=$(sed -n 's/.*HIL-BEGIN .*uptime_s=\([0-9.]*\).*/\1/p' "$log" | head -n 1)
end_s=$(sed -n 's/.* uptime_s=\([0-9.]*\).*/\1/p' <<<"$end")

# Files the guest sent between HIL-FILE-BEGIN/END markers.
awk -v dir="$out" '
  /^HIL-FILE-BEGIN / { f = dir "/" $2; printf "" > f; next }
  /^HIL-FILE-END /   { close(f); f = ""; next }
  f != ""            { print >> f }
' "$log"

check=ok
if [ -f "$here/scenarios/$scenario.check.py" ]; then
  if ! python3 "$here/scenarios/$scenario.check.py" "$out"; then check=failed; fi
fi

summary="qemu ${elapsed} s wall (guest: booted at ${boot_s:-?} s, ended at ${end_s:-?} s uptime), peak RSS $((${maxrss_kib:-0} / 1024)) MiB"
echo "$summary" >"$out/summary.txt"
if [ "$status" = 0 ] && [ "$check" = ok ]; then
  printf 'hil-run: %s: PASS (%s)\n' "$scenario" "$summary"
  exit 0
fi
[ "$status" != 0 ] && fail "the guest scenario exited with status $status ($summary); failed checks:
$(grep -a '^HIL-CHECK FAIL' "$log" || echo '  (none recorded: see the log)')"
fail "the host check of the guest's files failed ($summary)"

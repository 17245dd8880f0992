#!/usr/bin/env bash
# Build the hardware-in-the-loop VM: a Debian kernel and a small initramfs with the test drivers
# (i2c-dev, i2c-stub, v4l2loopback, and tools/hil/kmod's I2C fault injector and GPIO chip),
# busybox, kmod, i2c-tools, v4l2-ctl, an x86_64 `ducklane` binary and the scenario scripts.
# Idempotent and non-interactive; downloads and extracted kernels are cached under $HIL_CACHE
# (default tools/hil/cache/, gitignored).
#
# usage: tools/hil/build.sh [DUCKLANE_BINARY]
#   DUCKLANE_BINARY  an x86_64 ducklane; CI passes the test suite's (checked profile: overflow
#                    checks on), and its shared libraries are copied in beside it. Without it,
#                    the static release binary is built here with
#                    RUSTFLAGS="-C target-feature=+crt-static" cargo build --release \
#                        --target x86_64-unknown-linux-gnu --bin ducklane
# environment:
#   HIL_KERNEL       kernel version to use (e.g. 6.1.0-58-amd64) instead of the one
#                    linux-image-amd64 depends on today.
#   HIL_CACHE        cache folder (default tools/hil/cache); ci.sh points it outside the clone so
#                    that downloads survive between CI runs.
#
# Outputs: $HIL_CACHE/vmlinux (the uncompressed kernel, booted through PVH),
# $HIL_CACHE/initramfs.cpio.gz and $HIL_CACHE/kernel.txt (the version). run.sh boots them.
set -euo pipefail

here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
cache=${HIL_CACHE:-$here/cache}
say() { printf 'hil-build: %s\n' "$*" >&2; }
die() { printf 'hil-build: error: %s\n' "$*" >&2; exit 1; }
trap 'die "line $LINENO failed: $BASH_COMMAND"' ERR
[ "$(id -u)" = 0 ] || die "run as root: it installs Debian packages and creates /dev/console in the initramfs"
t_start=$(date +%s.%N)

export DEBIAN_FRONTEND=noninteractive
apt_updated=0
apt_update() {
  if [ "$apt_updated" = 0 ]; then
    say "apt-get update"
    apt-get update -qq
    apt_updated=1
  fi
}
# usage: apt_need [-t RELEASE] PACKAGE...
apt_need() {
  local missing=() release=() p
  if [ "${1:-}" = -t ]; then release=(-t "$2"); shift 2; fi
  for p in "$@"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  if [ ${#missing[@]} -gt 0 ]; then
    apt_update
    say "apt-get install ${missing[*]}"
    apt-get install -y -qq --no-install-recommends "${release[@]}" "${missing[@]}" >/dev/null
  fi
}

# ---- host tools ---------------------------------------------------------------------------------
apt_need busybox-static kmod i2c-tools v4l-utils cpio dkms xz-utils file time binutils
# qemu-system-x86 comes from the suite the qemu packages already here come from: .ci/run takes
# qemu-user 10 from bookworm-backports, and that suite's qemu-utils breaks bookworm's
# qemu-system-common 7.2 (apt: "pkgProblemResolver::Resolve generated breaks").
if dpkg-query -W -f='${Version}\n' qemu-user qemu-user-static qemu-utils 2>/dev/null | grep -q '~bpo12'; then
  apt_need -t bookworm-backports qemu-system-x86
else
  apt_need qemu-system-x86
fi

# ---- kernel version ------------------------------------------------------------------------------
# Debian moves linux-image-amd64 forward over time: resolve the version now, and fetch image and
# headers of that same version.
resolve_kernel() {
  apt-cache depends linux-image-amd64 2>/dev/null |
    awk '$1 == "Depends:" && $2 ~ /^linux-image-/ { sub(/^linux-image-/, "", $2); print $2; exit }'
}
kver=${HIL_KERNEL:-$(resolve_kernel)}
if [ -z "$kver" ]; then
  apt_update
  kver=$(resolve_kernel)
fi
[ -n "$kver" ] || die "could not resolve the kernel version: 'apt-cache depends linux-image-amd64' names no linux-image-* package"
say "kernel $kver"

# ---- v4l2loopback for that kernel (DKMS) --------------------------------------------------------
apt_need "linux-headers-$kver" v4l2loopback-dkms
find_loopback() { find "/lib/modules/$kver/updates" -name 'v4l2loopback.ko*' 2>/dev/null | head -n1 || true; }
loopback_ko=$(find_loopback)
if [ -z "$loopback_ko" ]; then
  v4l2ver=$(dpkg-query -W -f='${Version}' v4l2loopback-dkms | sed 's/^[0-9]*://; s/-[^-]*$//')
  say "dkms install v4l2loopback/$v4l2ver for $kver"
  dkms install -m v4l2loopback -v "$v4l2ver" -k "$kver" >/dev/null
  loopback_ko=$(find_loopback)
fi
[ -n "$loopback_ko" ] || die "DKMS did not produce v4l2loopback.ko for $kver (see /var/lib/dkms/v4l2loopback/*/build/make.log)"

# ---- kernel image and modules (apt-get download, not installed) --------------------------------
mkdir -p "$cache/debs" "$cache/kernel"
# Keep only the current version in the cache.
find "$cache/debs" -name 'linux-image-*.deb' ! -name "linux-image-${kver}_*" -delete
find "$cache/kernel" -mindepth 1 -maxdepth 1 ! -name "$kver" -exec rm -rf {} +
deb=$(find "$cache/debs" -name "linux-image-${kver}_*.deb" | head -n1)
if [ -z "$deb" ]; then
  say "apt-get download linux-image-$kver"
  # apt's sandbox user cannot write into the cache folder; download as root without the warning.
  (cd "$cache/debs" && apt-get download -qq -o APT::Sandbox::User=root "linux-image-$kver") ||
    { apt_update; (cd "$cache/debs" && apt-get download -qq -o APT::Sandbox::User=root "linux-image-$kver"); }
  deb=$(find "$cache/debs" -name "linux-image-${kver}_*.deb" | head -n1)
fi
[ -n "$deb" ] || die "apt-get download linux-image-$kver left no .deb in $cache/debs"
kroot=$cache/kernel/$kver
if [ ! -f "$kroot/.extracted" ]; then
  say "extracting $(basename "$deb")"
  rm -rf "$kroot"
  mkdir -p "$kroot"
  dpkg-deb -x "$deb" "$kroot"
  touch "$kroot/.extracted"
fi
if [ ! -f "$kroot/vmlinux" ]; then
  python3 "$here/extract_vmlinux.py" "$kroot/boot/vmlinuz-$kver" "$kroot/vmlinux.tmp" >&2
  mv "$kroot/vmlinux.tmp" "$kroot/vmlinux"
fi
# tools/hil/kmod's modules (the I2C fault injector, the pulsed GPIO chip), built with kbuild
# against the same headers; rebuilt when a source is newer than its module.
kmods=(hil_i2c_fault hil_gpio)
kmod_build=$cache/kmod-build/$kver
for m in "${kmods[@]}"; do
  if [ ! -f "$kmod_build/$m.ko" ] || [ "$here/kmod/$m.c" -nt "$kmod_build/$m.ko" ]; then
    say "building tools/hil/kmod for $kver"
    rm -rf "$cache/kmod-build"
    mkdir -p "$kmod_build"
    cp "$here"/kmod/*.c "$here/kmod/Kbuild" "$kmod_build/"
    make -s -C "/lib/modules/$kver/build" M="$kmod_build" modules 2>&1 | grep -v 'Skipping BTF' >&2 || true
    break
  fi
done
for m in "${kmods[@]}"; do
  [ -f "$kmod_build/$m.ko" ] || die "building tools/hil/kmod/$m.c against linux-headers-$kver failed"
done
# The out-of-tree modules join the extracted tree so that modprobe resolves their dependencies.
mkdir -p "$kroot/lib/modules/$kver/updates/dkms" "$kroot/lib/modules/$kver/extra"
stale=0
cmp -s "$loopback_ko" "$kroot/lib/modules/$kver/updates/dkms/$(basename "$loopback_ko")" || stale=1
for m in "${kmods[@]}"; do
  cmp -s "$kmod_build/$m.ko" "$kroot/lib/modules/$kver/extra/$m.ko" || stale=1
done
if [ "$stale" = 1 ]; then
  cp "$loopback_ko" "$kroot/lib/modules/$kver/updates/dkms/"
  for m in "${kmods[@]}"; do cp "$kmod_build/$m.ko" "$kroot/lib/modules/$kver/extra/"; done
  depmod -b "$kroot" "$kver"
fi

# ---- the binary under test ----------------------------------------------------------------------
bin=${1:-}
if [ -z "$bin" ]; then
  say "building the static x86_64 ducklane"
  (cd "$repo" && RUSTFLAGS="-C target-feature=+crt-static" \
    cargo build --release --target x86_64-unknown-linux-gnu --bin ducklane)
  bin=$repo/target/x86_64-unknown-linux-gnu/release/ducklane
fi
[ -x "$bin" ] || die "ducklane binary $bin does not exist or is not executable"
desc=$(file -L "$bin")
case "$desc" in
  *x86-64*) ;;
  *) die "$bin must be an x86-64 ELF; file says: $desc" ;;
esac

# ---- initramfs ----------------------------------------------------------------------------------
root=$cache/root
rm -rf "$root"
mkdir -p "$root"/{bin,sbin,usr/bin,usr/sbin,lib,lib64,etc,proc,sys,dev,tmp,run,hil/scenarios}
ln -s lib "$root/usr/lib"

# Copy an ELF program and the shared libraries ldd lists for it, at their host paths.
copy_elf() {
  local src=$1 dst=$2 lib
  cp -L "$src" "$root$dst"
  { ldd "$src" 2>/dev/null || true; } | awk '{ for (i = 1; i <= NF; i++) if ($i ~ /^\//) print $i }' |
    while read -r lib; do
      [ -e "$root$lib" ] && continue
      mkdir -p "$root$(dirname "$lib")"
      cp -L "$lib" "$root$lib"
    done
}
copy_elf "$(command -v kmod)" /bin/kmod
for tool in modprobe rmmod insmod lsmod depmod modinfo; do ln -s /bin/kmod "$root/sbin/$tool"; done
for tool in i2cget i2cset i2cdump i2cdetect; do copy_elf "/usr/sbin/$tool" "/usr/sbin/$tool"; done
copy_elf "$(command -v v4l2-ctl)" /usr/bin/v4l2-ctl
# Debug info is of no use in the guest and would double the initramfs. A dynamically linked
# binary brings its libraries (copy_elf), a static one has none to bring.
copy_elf "$bin" /usr/bin/ducklane
objcopy --strip-debug "$root/usr/bin/ducklane"
# busybox-static for everything else; the real tools above take precedence over its applets.
cp /bin/busybox "$root/bin/busybox"
"$root/bin/busybox" --list-full | while read -r applet; do
  [ -e "$root/$applet" ] || [ -L "$root/$applet" ] || { mkdir -p "$root/$(dirname "$applet")"; ln -s /bin/busybox "$root/$applet"; }
done
mknod -m 600 "$root/dev/console" c 5 1

# The modules the scenarios load, with everything modules.dep says they need, in place so that
# the guest's modprobe finds them.
mods=(i2c-dev i2c-stub v4l2loopback hil_i2c_fault hil_gpio)
for m in "${mods[@]}"; do
  modprobe -d "$kroot" -S "$kver" --show-depends "$m" ||
    die "module $m not found for $kver (is it in linux-image-$kver, or built by DKMS?)"
done | awk '$1 == "insmod" { print $2 }' | sort -u | while read -r ko; do
  rel=${ko#"$kroot"}
  mkdir -p "$root$(dirname "$rel")"
  cp "$ko" "$root$rel"
done
for f in modules.order modules.builtin modules.builtin.modinfo; do
  [ -f "$kroot/lib/modules/$kver/$f" ] && cp "$kroot/lib/modules/$kver/$f" "$root/lib/modules/$kver/"
done
depmod -b "$root" "$kver"

cp "$here/guest/init" "$root/init"
cp "$here/guest/lib.sh" "$here/guest/hil.toml" "$root/hil/"
cp "$here"/scenarios/*.sh "$root/hil/scenarios/"
chmod 755 "$root/init" "$root"/hil/scenarios/*.sh

(cd "$root" && find . -print0 | LC_ALL=C sort -z | cpio --null -o -H newc --quiet) | gzip -1 >"$cache/initramfs.cpio.gz.tmp"
mv "$cache/initramfs.cpio.gz.tmp" "$cache/initramfs.cpio.gz"
ln -sfn "kernel/$kver/vmlinux" "$cache/vmlinux"
echo "$kver" >"$cache/kernel.txt"

t_end=$(date +%s.%N)
say "done in $(awk -v a="$t_start" -v b="$t_end" 'BEGIN { printf "%.1f", b - a }') s: kernel $kver, initramfs $(du -k "$cache/initramfs.cpio.gz" | cut -f1) KiB ($(du -sk "$root" | cut -f1) KiB unpacked)"

#!/usr/bin/env bash
# Runs udev/70-stairsense.rules against fake cameras with the real udev rule
# engine (`udevadm test`), without touching the host: inside a private mount
# namespace a made-up sysfs tree is bind-mounted over /sys, and /dev, /run and
# the rule directories are replaced by scratch copies, so only our rule file
# is loaded and nothing is written outside the namespace.
#
# Fake devices: a Daheng MER-502 (usb_device, vendor 2ba2) and a Vzense
# DCAM550U (usb_device, video4linux index 0 and 1, hidraw), plus a Daheng
# camera without a serial and a foreign device that must not match.
# Checks per device: GROUP, MODE, symlinks, TAG systemd, and that the usbfs
# memory parameter is raised from 16 to 1000 but left alone at 0 and 2000.
#
# Needs root and unshare(1) (util-linux); exits 0 on success, 1 with the
# failing expectation, 77 when the sandbox cannot be set up (caller decides).
# Usage: udev/test-rules.sh [RULES_FILE]
set -euo pipefail

rules=$(readlink -f "${1:-$(dirname "$0")/70-stairsense.rules}")

if [ "${STAIRSENSE_UDEV_INNER:-}" != 1 ]; then
  [ "$(id -u)" -eq 0 ] || { echo "udev/test-rules.sh: needs root" >&2; exit 77; }
  command -v udevadm >/dev/null || { echo "udev/test-rules.sh: udevadm missing" >&2; exit 77; }
  if ! unshare -m --propagation private true 2>/dev/null; then
    echo "udev/test-rules.sh: cannot create a mount namespace (unshare -m)" >&2
    exit 77
  fi
  work=$(mktemp -d /tmp/stairsense-udev.XXXXXX)
  rc=0
  STAIRSENSE_UDEV_INNER=1 STAIRSENSE_UDEV_WORK=$work unshare -m --propagation private "$0" "$rules" || rc=$?
  # The namespace (and its mounts) is gone now: the scratch dir can go too.
  rm -rf "$work"
  exit "$rc"
fi

# ---- inside the private mount namespace ----
work=$STAIRSENSE_UDEV_WORK
fail() { echo "udev rules test: FAIL: $*" >&2; exit 1; }

sys=$work/sys
mkdir -p "$sys/bus/usb" "$sys/bus/hid" "$sys/class/video4linux" "$sys/class/hidraw" \
  "$sys/module/usbcore/parameters"
# A real kernel attribute file ends in a newline.
printf '16\n' > "$sys/module/usbcore/parameters/usbfs_memory_mb"

# usb_dev PATH BUSNUM DEVNUM VENDOR PRODUCT [SERIAL]
usb_dev() {
  local d=$sys/devices/pci0000:00/0000:00:14.0/$1
  mkdir -p "$d"
  ln -sfn /sys/bus/usb "$d/subsystem"
  printf 'MAJOR=189\nMINOR=%d\nDEVNAME=bus/usb/%03d/%03d\nDEVTYPE=usb_device\nDRIVER=usb\nPRODUCT=%s/%s/100\nTYPE=239/2/1\nBUSNUM=%03d\nDEVNUM=%03d\n' \
    $(( ($2 - 1) * 128 + $3 - 1 )) "$2" "$3" "$4" "$5" "$2" "$3" > "$d/uevent"
  printf '%s\n' "$4" > "$d/idVendor"
  printf '%s\n' "$5" > "$d/idProduct"
  printf 'Maker %s\n' "$4" > "$d/manufacturer"
  printf 'Camera %s\n' "$5" > "$d/product"
  printf '0100\n' > "$d/bcdDevice"
  printf 'ef\n' > "$d/bDeviceClass"
  printf '%03d\n' "$2" > "$d/busnum"
  printf '%03d\n' "$3" > "$d/devnum"
  [ $# -ge 6 ] && printf '%s\n' "$6" > "$d/serial"
  echo "${d#"$work"}"
}
# usb_if USBDEV NAME NUMBER CLASS
usb_if() {
  local d=$work$1/$2
  mkdir -p "$d"
  ln -sfn /sys/bus/usb "$d/subsystem"
  printf 'DEVTYPE=usb_interface\nDRIVER=%s\nINTERFACE=%d/0/0\n' "$5" "$((16#$4))" > "$d/uevent"
  printf '%s\n' "$3" > "$d/bInterfaceNumber"
  printf '%s\n' "$4" > "$d/bInterfaceClass"
  printf '01\n' > "$d/bInterfaceSubClass"
  printf '00\n' > "$d/bInterfaceProtocol"
  echo "${d#"$work"}"
}
# class_dev PARENT CLASS NAME MAJOR MINOR [INDEX]
class_dev() {
  local d=$work$1/$2/$3
  mkdir -p "$d"
  ln -sfn "/sys/class/$2" "$d/subsystem"
  printf 'MAJOR=%d\nMINOR=%d\nDEVNAME=%s\n' "$4" "$5" "$3" > "$d/uevent"
  printf '%s:%s\n' "$4" "$5" > "$d/dev"
  [ $# -ge 6 ] && printf '%s\n' "$6" > "$d/index"
  echo "${d#"$work"}"
}

mer=$(usb_dev usb2/2-1 2 2 2ba2 4d55 "KJ0190120001")
mer_noserial=$(usb_dev usb2/2-3 2 4 2ba2 4d55)
vz=$(usb_dev usb1/1-2 1 3 2d40 0101 "GZ5502A0123")
vz_vc=$(usb_if "$vz" 1-2:1.0 00 0e uvcvideo)
vz_hid_if=$(usb_if "$vz" 1-2:1.2 02 03 usbhid)
video0=$(class_dev "$vz_vc" video4linux video0 81 0 0)
video1=$(class_dev "$vz_vc" video4linux video1 81 1 1)
hid=$vz_hid_if/0003:2D40:0101.0001
mkdir -p "$work$hid"; ln -sfn /sys/bus/hid "$work$hid/subsystem"
printf 'DRIVER=hid-generic\nHID_ID=0003:00002D40:00000101\nHID_NAME=Vzense DCAM550\n' > "$work$hid/uevent"
hidraw0=$(class_dev "$hid" hidraw hidraw0 240 0)
other=$(usb_dev usb1/1-4 1 5 046d 0825 "FOREIGN1")

# Replace what udevadm reads or writes with scratch copies.
mkdir -p "$work/dev" "$work/run" "$work/rules" "$work/etc"
mount --bind "$sys" /sys
mount -t tmpfs tmpfs /run
for n in null zero urandom random full; do
  [ -e "/dev/$n" ] || continue
  : > "$work/dev/$n"
  mount --bind "/dev/$n" "$work/dev/$n"
done
mount --bind "$work/dev" /dev
cp "$rules" "$work/rules/"
for d in /etc/udev/rules.d /usr/lib/udev/rules.d /lib/udev/rules.d /usr/local/lib/udev/rules.d; do
  [ -d "$d" ] && mount --bind "$work/rules" "$d"
done
# The rule's group must resolve; on the build machine it may not exist yet.
cp /etc/group "$work/etc/group"
grep -q '^stairsense:' "$work/etc/group" || echo 'stairsense:x:990:' >> "$work/etc/group"
mount --bind "$work/etc/group" /etc/group
gid=$(getent group stairsense | cut -d: -f3)
rname=$(basename "$rules" | sed 's/\./\\./g')

# test_dev SYSPATH -> prints udevadm's "key=value" properties and the apply lines
test_dev() {
  SYSTEMD_DEVICE_VERIFY_SYSFS=0 udevadm test --action=add "$1" > "$work/out" 2>&1 || { cat "$work/out" >&2; fail "udevadm test $1 failed"; }
  # Any complaint about our file is an error.
  if grep -E "$rname:[0-9]+[: ]" "$work/out" | grep -iE "invalid|unknown|error|fail|ignor|warn|not |deprecat" >&2; then
    fail "udevadm reports problems in the rules file"
  fi
  cat "$work/out"
}
expect() { # OUTPUT-FILE DESCRIPTION REGEX
  grep -qE "$3" "$1" || { sed 's/^/    /' "$1" >&2; fail "$2: expected /$3/"; }
}
reject() {
  if grep -qE "$3" "$1"; then sed 's/^/    /' "$1" >&2; fail "$2: did not expect /$3/"; fi
}

check() { # SYSPATH NAME GROUP-EXPECTED SYMLINK... ('-' for none)
  local p=$1 name=$2 group=$3; shift 3
  test_dev "$p" > "$work/$name.out"
  local o=$work/$name.out
  if [ "$group" = none ]; then
    reject "$o" "$name" "$rname:[0-9]+ (GROUP|MODE|LINK)"
    reject "$o" "$name" "stairsense/"
    return
  fi
  expect "$o" "$name group" "$rname:[0-9]+ GROUP $gid\$"
  expect "$o" "$name mode" "$rname:[0-9]+ MODE 0660\$"
  expect "$o" "$name systemd tag" "^(TAGS|CURRENT_TAGS)=.*:systemd:"
  for l in "$@"; do
    if [ "$l" = - ]; then
      reject "$o" "$name (no serial)" "DEVLINKS=.*stairsense/"
    else
      expect "$o" "$name symlink $l" "^DEVLINKS=(.* )?/dev/stairsense/$l( |$)"
    fi
  done
}

check "$mer" mer502 stairsense mer502-KJ0190120001
usbfs=$(cat "$sys/module/usbcore/parameters/usbfs_memory_mb")
[ "$usbfs" = 1000 ] || fail "usbfs_memory_mb not raised to 1000 (is $usbfs)"
printf '0\n' > "$sys/module/usbcore/parameters/usbfs_memory_mb"
check "$mer_noserial" mer502-noserial stairsense -
[ "$(cat "$sys/module/usbcore/parameters/usbfs_memory_mb")" = 0 ] || fail "usbfs_memory_mb=0 (unlimited) was changed"
printf '2000\n' > "$sys/module/usbcore/parameters/usbfs_memory_mb"
check "$mer" mer502-high stairsense mer502-KJ0190120001
[ "$(cat "$sys/module/usbcore/parameters/usbfs_memory_mb")" = 2000 ] || fail "usbfs_memory_mb=2000 was lowered"
check "$vz" dcam550-usb stairsense dcam550-usb-GZ5502A0123
check "$video0" dcam550-video0 stairsense dcam550-video-GZ5502A0123
reject "$work/dcam550-video0.out" "video0" "index0"
check "$video1" dcam550-video1 stairsense dcam550-video-GZ5502A0123-index1
check "$hidraw0" dcam550-hidraw stairsense dcam550-hidraw-GZ5502A0123 dcam550-hidraw-GZ5502A0123-if02
check "$other" foreign none
printf '2\n' > "$sys/module/usbcore/parameters/usbfs_memory_mb"
check "$other" foreign-usbfs none
[ "$(cat "$sys/module/usbcore/parameters/usbfs_memory_mb")" = 2 ] || fail "usbfs_memory_mb changed for a non-Daheng device"
echo "udev rules test: 9 events on 7 fake devices passed"

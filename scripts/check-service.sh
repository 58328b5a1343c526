#!/usr/bin/env bash
# Checks the service files without installing anything on the host:
#   1. systemd/stairsense.service: `systemd-analyze verify` must print nothing
#      (it exits 0 on unknown keys and bad values, so any output fails), run on
#      a copy whose ExecStart= points at the built binary (or a stand-in when
#      none is built: verify only checks that the program exists).
#   2. `systemd-analyze security --offline=yes`: overall exposure must be
#      <= 3.0 (override with STAIRSENSE_MAX_EXPOSURE); the figure is printed.
#   3. The unit's security-relevant settings that the daemon depends on are
#      still there (Type=notify, no PrivateTmp/PrivateDevices/RemoveIPC, ...).
#   4. sysusers.d and tmpfiles.d files applied to a scratch root
#      (systemd-sysusers/systemd-tmpfiles --root): user, group, dirs, modes.
#   5. udev/70-stairsense.rules through the real udev rule engine against fake
#      cameras (udev/test-rules.sh, in a private mount namespace).
#   6. Seccomp: when strace and a built binary exist, every system call that
#      `stairsense replay` makes (and the iceoryx2 round-trip test binary, when
#      built) must be allowed by the unit's SystemCallFilter=.
# Quiet on success except one summary line. Needs root on a Debian 12 machine;
# installs systemd, udev and strace with apt-get when missing. Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$PWD
max_exposure=${STAIRSENSE_MAX_EXPOSURE:-3.0}

die() { echo "check-service: FAIL: $*" >&2; exit 1; }

need=()
command -v systemd-analyze >/dev/null 2>&1 || need+=(systemd)
command -v udevadm >/dev/null 2>&1 || need+=(udev)
command -v strace >/dev/null 2>&1 || need+=(strace)
command -v unshare >/dev/null 2>&1 || need+=(util-linux)
if [ ${#need[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  { $SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need[@]}"; } \
    >/dev/null 2>&1 || die "apt-get install ${need[*]} failed"
fi

tmp=$(mktemp -d /tmp/stairsense-check-service.XXXXXX)
trap 'rm -rf "$tmp"' EXIT
unit=systemd/stairsense.service

# A built binary, newest first; else a stand-in (verify only checks it exists).
bin=""
for b in target/release/stairsense target/ci/stairsense target/debug/stairsense; do
  if [ -x "$b" ] && { [ -z "$bin" ] || [ "$b" -nt "$bin" ]; }; then bin=$b; fi
done
if [ -n "$bin" ]; then
  exe=$repo/$bin
else
  exe=$tmp/stairsense
  printf '#!/bin/sh\nexit 0\n' > "$exe"; chmod 755 "$exe"
fi

# ---- 1. verify ----
grep -q '^ExecStart=/usr/bin/stairsense ' "$unit" || die "$unit: ExecStart= must run /usr/bin/stairsense"
sed "s#^ExecStart=/usr/bin/stairsense #ExecStart=$exe #" "$unit" > "$tmp/stairsense.service"
if ! out=$(systemd-analyze verify "$tmp/stairsense.service" 2>&1) || [ -n "$out" ]; then
  echo "$out" >&2
  die "systemd-analyze verify $unit reported problems"
fi

# ---- 2. security exposure ----
sec=$(systemd-analyze security --offline=yes "$tmp/stairsense.service" 2>&1) || true
exposure=$(printf '%s\n' "$sec" | sed -n 's/.*Overall exposure level for stairsense.service: \([0-9.]*\).*/\1/p')
[ -n "$exposure" ] || { echo "$sec" >&2; die "no exposure figure from systemd-analyze security"; }
if ! awk -v e="$exposure" -v m="$max_exposure" 'BEGIN { exit !(e <= m) }'; then
  printf '%s\n' "$sec" | grep '✗' >&2 || true
  die "systemd-analyze security: exposure $exposure > $max_exposure"
fi

# ---- 3. settings the daemon relies on ----
for want in '^Type=notify$' '^WatchdogSec=' '^Restart=on-failure$' '^User=stairsense$' \
    '^DevicePolicy=closed$' '^DeviceAllow=char-usb_device rw$' '^DeviceAllow=char-video4linux rw$' \
    '^DeviceAllow=char-hidraw rw$' '^ProtectSystem=strict$' '^ReadWritePaths=.*/dev/shm' \
    '^ReadWritePaths=.*/tmp/iceoryx2' '^LimitRTPRIO=[1-9]' '^LimitMEMLOCK=' '^SystemCallFilter=@system-service$'; do
  grep -qE "$want" "$unit" || die "$unit: missing /$want/"
done
for bad in '^PrivateTmp=(yes|true|1|on)' '^PrivateDevices=(yes|true|1|on)' '^RemoveIPC=(yes|true|1|on)' \
    '^RestrictRealtime=(yes|true|1|on)' '^SystemCallFilter=~.*@resources' '^PrivateIPC=(yes|true|1|on)' \
    '^DynamicUser=(yes|true|1|on)'; do
  if grep -qE "$bad" "$unit"; then die "$unit: /$bad/ would break cameras, iceoryx2 or real-time threads"; fi
done

# ---- 4. sysusers.d + tmpfiles.d on a scratch root ----
root=$tmp/root
mkdir -p "$root/etc" "$root/tmp" "$root/var/lib"
# Start from a base passwd/group like a fresh Debian (plugdev must exist: the
# unit's SupplementaryGroups=).
grep -E '^(root|daemon|nogroup|plugdev):' /etc/group > "$root/etc/group"
grep -E '^(root|daemon|nobody):' /etc/passwd > "$root/etc/passwd"
grep -q '^plugdev:' "$root/etc/group" || die "group plugdev missing on this system (SupplementaryGroups=plugdev)"
if ! out=$(systemd-sysusers --root="$root" "$repo/systemd/sysusers.d/stairsense.conf" 2>&1); then
  echo "$out" >&2; die "systemd-sysusers failed"
fi
pw=$(grep '^stairsense:' "$root/etc/passwd") || die "sysusers created no user stairsense"
grep -q '^stairsense:' "$root/etc/group" || die "sysusers created no group stairsense"
uid=$(cut -d: -f3 <<<"$pw")
[ "$uid" -lt 1000 ] && [ "$uid" -gt 0 ] || die "user stairsense is not a system user (uid $uid)"
case $pw in *:/var/lib/stairsense:/usr/sbin/nologin) ;; *) die "user stairsense: unexpected home/shell: $pw";; esac
if ! out=$(systemd-tmpfiles --root="$root" --create "$repo/systemd/tmpfiles.d/stairsense.conf" 2>&1) || [ -n "$out" ]; then
  echo "$out" >&2; die "systemd-tmpfiles reported problems"
fi
gid=$(grep '^stairsense:' "$root/etc/group" | cut -d: -f3)
for spec in "etc/stairsense 755 0 0" "var/lib/stairsense 750 $uid $gid" "tmp/iceoryx2 2770 0 $gid"; do
  read -r p mode u g <<<"$spec"
  got=$(stat -c '%a %u %g' "$root/$p" 2>/dev/null) || die "tmpfiles did not create /$p"
  [ "$got" = "$mode $u $g" ] || die "/$p: mode/owner '$got', expected '$mode $u $g'"
done

# ---- 5. udev rules ----
rc=0
out=$(bash udev/test-rules.sh udev/70-stairsense.rules 2>&1) || rc=$?
if [ "$rc" -eq 77 ]; then
  echo "$out" >&2
  [ "${STAIRSENSE_ALLOW_NO_UDEV_SANDBOX:-}" = 1 ] || die "udev rules test could not run (set STAIRSENSE_ALLOW_NO_UDEV_SANDBOX=1 to skip)"
  udev_summary="udev test SKIPPED"
elif [ "$rc" -ne 0 ]; then
  echo "$out" >&2; die "udev rules test failed"
else
  udev_summary=$(sed -n 's/^udev rules test: //p' <<<"$out" | tail -1)
fi

# ---- 6. seccomp filter against real system calls ----
# Expand a systemd syscall group (@name) recursively into syscall names.
expand() {
  local g
  systemd-analyze syscall-filter "$1" | sed -n '2,$p' | grep -vE '^[[:space:]]*(#|$)' | tr -d ' \t' |
    while read -r g; do case $g in @*) expand "$g" ;; *) echo "$g" ;; esac; done
}
seccomp_summary="seccomp not checked (no strace or no built binary)"
if [ -n "$bin" ] && command -v strace >/dev/null 2>&1; then
  allow=()
  deny=()
  # A leading "~" makes the whole line a deny list.
  while read -r line; do
    v=${line#SystemCallFilter=}
    case $v in
      ~*) read -r -a items <<<"${v#\~}"; deny+=("${items[@]}") ;;
      *) read -r -a items <<<"$v"; allow+=("${items[@]}") ;;
    esac
  done < <(grep '^SystemCallFilter=' "$unit")
  for g in "${allow[@]}"; do case $g in @*) expand "$g" ;; *) echo "$g" ;; esac; done | sort -u > "$tmp/allow"
  for g in "${deny[@]}"; do case $g in @*) expand "$g" ;; *) echo "$g" ;; esac; done | sort -u > "$tmp/deny"
  comm -23 "$tmp/allow" "$tmp/deny" > "$tmp/allowed"
  traced=("replay")
  dump=""; for d in hw-mocks/dumps/*.mcap; do [ -f "$d" ] && { dump=$d; break; }; done
  [ -n "$dump" ] || die "no committed dump in hw-mocks/dumps for the seccomp check"
  # Publishing on (as the daemon does), under a prefix of its own.
  strace -f -qq -o "$tmp/strace.replay" "$exe" replay --fast --max-frames 5 --prefix "check-service/$$/" "$dump" >/dev/null 2>&1 ||
    die "stairsense replay failed under strace"
  # The daemon on the camera drivers: the MER-502 driver on libaravis's fake
  # camera and the DCAM550 SDK backend on the fake SDK (GLib threads, dlopen,
  # the SDK's calls), then a recording from the GigE Vision simulator (UDP).
  fakesdk=""
  for f in "$(dirname "$exe")/deps/libvzense_api.so" "$(dirname "$exe")/libvzense_api.so"; do
    [ -f "$f" ] && { fakesdk=$f; break; }
  done
  if [ -n "$fakesdk" ]; then
    cat > "$tmp/fake.toml" <<EOF_CFG
[sensors.polarization]
device_id = "Fake_1"
fake_genicam = "$repo/hw-mocks/data/fake-mer502.xml"
[sensors.tof]
backend = "sdk"
[sensors.tof.sdk]
sdk_path = "$fakesdk"
[publish]
prefix = "check-service-cam/$$/"
EOF_CFG
    STAIRSENSE_FAKE_VZENSE_DUMP=$repo/$dump timeout -s TERM 3 strace -f -qq -o "$tmp/strace.cameras" \
      "$exe" run --config "$tmp/fake.toml" >/dev/null 2>&1 || true
    grep -q 'libvzense_api.so' "$tmp/strace.cameras" || die "the traced daemon never loaded the fake SDK"
    traced+=("run on fake cameras")
  fi
  if command -v arv-fake-gv-camera-0.8 >/dev/null 2>&1; then
    arv-fake-gv-camera-0.8 -i 127.0.0.1 -s SECCOMP >/dev/null 2>&1 &
    gv=$!
    sleep 1
    printf '[sensors.polarization]\ndevice_id = "127.0.0.1"\nfps = 5\n' > "$tmp/gige.toml"
    strace -f -qq -o "$tmp/strace.gige" "$exe" record --config "$tmp/gige.toml" -o "$tmp/gige.mcap" --seconds 1 \
      >/dev/null 2>&1 || true
    grep -qE '^[0-9]+ +(recvmsg|recvfrom|recvmmsg)\(' "$tmp/strace.gige" || die "the traced GigE recording received nothing"
    kill "$gv" 2>/dev/null || true
    wait "$gv" 2>/dev/null || true
    traced+=("GigE record")
  fi
  # The iceoryx2 round trip (publisher and subscriber processes), when built.
  ipc=""
  for f in target/ci/deps/ipc_roundtrip-* target/debug/deps/ipc_roundtrip-*; do
    [[ $f =~ -[0-9a-f]{16}$ ]] && [ -x "$f" ] || continue
    if [ -z "$ipc" ] || [ "$f" -nt "$ipc" ]; then ipc=$f; fi
  done
  if [ -n "$ipc" ]; then
    # Test outcome under strace does not matter here, only the calls made.
    # Python subscribers are skipped: they never run under this unit.
    timeout 120 strace -f -qq -o "$tmp/strace.ipc" "$ipc" --test-threads=1 --skip python >/dev/null 2>&1 || true
    traced+=("iceoryx2 round trip")
  fi
  cat "$tmp"/strace.* | sed -E 's/^[0-9]+ +//; s/^<\.\.\. ([a-z0-9_]+) resumed>.*/\1/; s/^([a-z0-9_]+)\(.*/\1/' |
    grep -E '^[a-z0-9_]+$' | sort -u > "$tmp/used"
  [ -s "$tmp/used" ] || die "strace recorded no system calls"
  missing=$(comm -23 "$tmp/used" "$tmp/allowed")
  [ -z "$missing" ] || die "system calls used but filtered by SystemCallFilter=: $(echo $missing)"
  seccomp_summary="seccomp allows all $(wc -l < "$tmp/used") syscalls of $(IFS=,; echo "${traced[*]}")"
fi

echo "check-service: ok: verify clean, security exposure $exposure (<= $max_exposure), sysusers/tmpfiles ok, $udev_summary, $seccomp_summary"

#!/usr/bin/env bash
# Builds the Debian package with cargo-deb and checks what it would install,
# without installing it on this machine:
#   - control fields (Package, Architecture, Depends with libc6 and systemd),
#     maintainer scripts (sh -n; sysusers/tmpfiles/udev steps present, no
#     leftover #DEBHELPER# token), conffiles (/etc/stairsense/stairsense.toml);
#   - the file list: binary, unit, udev rules, sysusers.d, tmpfiles.d,
#     modules-load.d, default config; packaged copies identical to the repo's;
#   - unpacked into a scratch root (dpkg -x): the packaged binary's --version,
#     the packaged config accepted by the packaged binary (a short replay of a
#     committed dump with --config), `systemd-analyze verify --root=` on the
#     packaged unit, and sysusers/tmpfiles applied to that root;
#   - installed with dpkg -i into a throw-away overlay of this machine's root
#     and booted with systemd-nspawn: the service itself started, stopped,
#     restarted, and its sandbox probed (packaging/boot-test.sh; skipped with a
#     note when the machine cannot do that, unless STAIRSENSE_REQUIRE_BOOT_TEST=1;
#     STAIRSENSE_SKIP_BOOT_TEST=1 skips it; STAIRSENSE_BOOT_TEST_DUMP=FILE
#     replays a longer dump so the SIGTERM stop is checked too).
# By default the package is built with `cargo deb` (a release build, shared
# with other builds in target/release). With STAIRSENSE_DEB_NO_BUILD=1 it
# packages the existing target/release/stairsense (`cargo deb --no-build`).
# STAIRSENSE_DEB_PROFILE=ci packages the CI profile's build instead (same
# optimisation, debug assertions on; only to save CI a second full build).
# Quiet on success except one summary line. Needs root on Debian 12 for
# apt-get (dpkg-dev, systemd) when they are missing; installs cargo-deb from
# crates.io (`cargo install cargo-deb --locked`, built from source) if absent.
set -euo pipefail
cd "$(dirname "$0")/.."
start=$(date +%s)

die() { echo "check-deb: FAIL: $*" >&2; exit 1; }

need=()
command -v dpkg-deb >/dev/null 2>&1 || need+=(dpkg)
command -v dpkg-shlibdeps >/dev/null 2>&1 || need+=(dpkg-dev)
command -v systemd-analyze >/dev/null 2>&1 || need+=(systemd)
if [ ${#need[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  { $SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need[@]}"; } \
    >/dev/null 2>&1 || die "apt-get install ${need[*]} failed"
fi
command -v cargo >/dev/null 2>&1 || die "cargo not found (install Rust first)"
if ! cargo deb --version >/dev/null 2>&1; then
  cargo install cargo-deb --locked >/dev/null 2>&1 || die "cargo install cargo-deb --locked failed"
fi

tmp=$(mktemp -d /tmp/stairsense-check-deb.XXXXXX)
trap 'rm -rf "$tmp"' EXIT
outdir=target/debian
mkdir -p "$outdir"

# ---- build ----
# The detector's runtime library comes from the onnxruntime wheel in .venv.
bash packaging/stage-onnxruntime.sh || die "packaging/stage-onnxruntime.sh failed"
args=(deb -p stairsense --output "$outdir/")
[ "${STAIRSENSE_DEB_NO_BUILD:-}" = 1 ] && args+=(--no-build)
[ -n "${STAIRSENSE_DEB_PROFILE:-}" ] && args+=(--profile "$STAIRSENSE_DEB_PROFILE")
if ! cargo "${args[@]}" > "$tmp/build.log" 2>&1; then
  tail -40 "$tmp/build.log" >&2
  die "cargo ${args[*]} failed"
fi
deb=$(grep -E '\.deb$' "$tmp/build.log" | tail -1)
[ -f "$deb" ] || { tail -20 "$tmp/build.log" >&2; die "cargo deb printed no .deb path"; }

# ---- control ----
dpkg-deb -I "$deb" >/dev/null || die "dpkg-deb -I $deb failed"
field() { dpkg-deb -f "$deb" "$1"; }
[ "$(field Package)" = stairsense ] || die "Package: $(field Package)"
[ "$(field Architecture)" = "$(dpkg --print-architecture)" ] || die "Architecture: $(field Architecture)"
depends=$(field Depends)
grep -q 'libc6' <<<"$depends" || die "Depends lacks libc6 (\$auto): $depends"
grep -q 'systemd' <<<"$depends" || die "Depends lacks systemd (sysusers/tmpfiles): $depends"
grep -q 'libaravis' <<<"$depends" || die "Depends lacks libaravis (\$auto, the MER-502 driver): $depends"
ctl=$tmp/control
dpkg-deb -e "$deb" "$ctl"
grep -qx /etc/stairsense/stairsense.toml "$ctl/conffiles" 2>/dev/null || die "/etc/stairsense/stairsense.toml is not a conffile"
[ "$(sort "$ctl/conffiles" | uniq -d)" = "" ] || die "duplicate conffiles entries"
for s in postinst postrm; do
  [ -x "$ctl/$s" ] || die "maintainer script $s missing or not executable"
  sh -n "$ctl/$s" || die "$s: shell syntax error"
  if grep -q '#DEBHELPER#' "$ctl/$s"; then die "$s: #DEBHELPER# token left unreplaced"; fi
done
grep -q 'systemd-sysusers.*stairsense.conf' "$ctl/postinst" || die "postinst does not run systemd-sysusers"
grep -q 'systemd-tmpfiles --create.*stairsense.conf' "$ctl/postinst" || die "postinst does not run systemd-tmpfiles"
grep -q 'udevadm control --reload-rules' "$ctl/postinst" || die "postinst does not reload udev rules"
grep -q 'deb-systemd-helper' "$ctl/postinst" || die "postinst does not register the unit"
if grep -qE 'deb-systemd-invoke (start|restart)|systemctl .*start' "$ctl/postinst"; then
  die "postinst starts the service (it must stay disabled until the cameras are configured)"
fi

# ---- file list ----
dpkg-deb -c "$deb" > "$tmp/list"
awk '{print $NF}' "$tmp/list" | sed 's#^\./#/#' > "$tmp/files"
lib_or_usr() { grep -qxE "(/usr)?$1" "$tmp/files"; }
for f in /usr/bin/stairsense /etc/stairsense/stairsense.toml /usr/lib/sysusers.d/stairsense.conf \
    /usr/lib/tmpfiles.d/stairsense.conf /usr/lib/modules-load.d/stairsense.conf \
    /usr/lib/stairsense/libonnxruntime.so /usr/share/doc/stairsense/onnxruntime-NOTICE.txt; do
  grep -qx "$f" "$tmp/files" || die "package lacks $f"
done
lib_or_usr /lib/systemd/system/stairsense.service || die "package lacks the unit in /usr/lib/systemd/system"
lib_or_usr /lib/udev/rules.d/70-stairsense.rules || die "package lacks the udev rules in /usr/lib/udev/rules.d"
grep -qE '^-rwxr-xr-x (root/root|0/0) .* \./usr/bin/stairsense$' "$tmp/list" || die "/usr/bin/stairsense is not root-owned 0755"

# ---- unpacked into a scratch root ----
root=$tmp/root
dpkg -x "$deb" "$root"
first() { local f; for f in "$@"; do [ -e "$f" ] && { echo "$f"; return; }; done; echo "$1"; }
unit=$(first "$root"/usr/lib/systemd/system/stairsense.service "$root"/lib/systemd/system/stairsense.service)
rules=$(first "$root"/usr/lib/udev/rules.d/70-stairsense.rules "$root"/lib/udev/rules.d/70-stairsense.rules)
for pair in "$unit systemd/stairsense.service" "$rules udev/70-stairsense.rules" \
    "$root/etc/stairsense/stairsense.toml packaging/stairsense.toml" \
    "$root/usr/lib/sysusers.d/stairsense.conf systemd/sysusers.d/stairsense.conf" \
    "$root/usr/lib/tmpfiles.d/stairsense.conf systemd/tmpfiles.d/stairsense.conf" \
    "$root/usr/lib/modules-load.d/stairsense.conf packaging/modules-load.conf"; do
  read -r a b <<<"$pair"
  cmp -s "$a" "$b" || die "packaged ${a#"$root"} differs from $b"
done
pkgbin=$root/usr/bin/stairsense
ver=$("$pkgbin" --version 2>&1) || die "packaged binary: --version failed: $ver"
grep -q "$(field Version | sed 's/-[0-9]*$//')" <<<"$ver" || die "packaged binary reports '$ver', package is $(field Version)"
dump=$(first hw-mocks/dumps/*.mcap)
[ -f "$dump" ] || dump=""
[ -n "$dump" ] || die "no committed dump in hw-mocks/dumps to check the default config with"
if ! out=$("$pkgbin" replay --fast --max-frames 3 --no-publish --config "$root/etc/stairsense/stairsense.toml" "$dump" 2>&1); then
  tail -5 <<<"$out" >&2; die "packaged binary rejects the packaged /etc/stairsense/stairsense.toml"
fi
# The packaged ONNX Runtime runs the detector (the packaged binary, a committed tiny model).
cmp -s "$root/usr/lib/stairsense/libonnxruntime.so" target/onnxruntime/libonnxruntime.so || die "packaged libonnxruntime.so differs from the staged one"
if ! out=$("$pkgbin" detect --runtime "$root/usr/lib/stairsense/libonnxruntime.so" \
    --model tests/data/detect/raw_const.onnx --json "$dump" 2>&1); then
  tail -5 <<<"$out" >&2; die "packaged binary cannot run the detector on the packaged libonnxruntime.so"
fi
grep -q '"upstairs"' <<<"$out" || die "detector on the packaged runtime gave no detections: $out"
# verify --root needs the standard units (sysinit.target, ...) inside the root.
mkdir -p "$root/usr/lib/systemd/system"
cp -an /usr/lib/systemd/system/. "$root/usr/lib/systemd/system/" 2>/dev/null || true
if ! out=$(systemd-analyze verify --root="$root" stairsense.service 2>&1) || [ -n "$out" ]; then
  echo "$out" >&2; die "systemd-analyze verify --root=<unpacked package> stairsense.service reported problems"
fi
exposure=$(systemd-analyze security --offline=yes --root="$root" stairsense.service 2>/dev/null |
  sed -n 's/.*Overall exposure level for stairsense.service: \([0-9.]*\).*/\1/p')
[ -n "$exposure" ] || die "systemd-analyze security --root=<unpacked package> gave no figure"
mkdir -p "$root/etc" "$root/tmp" "$root/var/lib"
grep -E '^(root|daemon|nogroup|plugdev):' /etc/group > "$root/etc/group"
grep -E '^(root|daemon|nobody):' /etc/passwd > "$root/etc/passwd"
systemd-sysusers --root="$root" > "$tmp/sysusers.log" 2>&1 || { cat "$tmp/sysusers.log" >&2; die "systemd-sysusers --root failed"; }
grep -q '^stairsense:' "$root/etc/passwd" || die "packaged sysusers.d created no user stairsense"
out=$(systemd-tmpfiles --root="$root" --create stairsense.conf 2>&1) || { echo "$out" >&2; die "systemd-tmpfiles --root failed"; }
[ -d "$root/tmp/iceoryx2" ] && [ -d "$root/var/lib/stairsense" ] || die "packaged tmpfiles.d created no /tmp/iceoryx2 or /var/lib/stairsense"

# ---- installed and booted (packaging/boot-test.sh) ----
boot="boot test skipped (STAIRSENSE_SKIP_BOOT_TEST=1)"
if [ "${STAIRSENSE_SKIP_BOOT_TEST:-}" != 1 ]; then
  if ! command -v systemd-nspawn >/dev/null 2>&1; then
    SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    { $SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends systemd-container; } \
      >/dev/null 2>&1 || true
  fi
  rc=0
  out=$(bash packaging/boot-test.sh "$deb" ${STAIRSENSE_BOOT_TEST_DUMP:+"$STAIRSENSE_BOOT_TEST_DUMP"} 2>&1) || rc=$?
  if [ "$rc" -eq 0 ]; then
    boot=$(sed -n 's/^boot-test: \([0-9]* checks passed\).*/\1 in a booted container/p' <<<"$out")
  elif [ "$rc" -eq 77 ] && [ "${STAIRSENSE_REQUIRE_BOOT_TEST:-}" != 1 ]; then
    boot="boot test SKIPPED ($(tail -1 <<<"$out" | sed 's/^boot-test: //'))"
  else
    echo "$out" >&2
    die "packaging/boot-test.sh failed"
  fi
fi

size=$(stat -c %s "$deb")
echo "check-deb: ok: $(basename "$deb") ($((size / 1024)) KiB, $(wc -l < "$tmp/files") entries), unpacked unit verifies (exposure $exposure), config accepted, $ver, $boot, $(( $(date +%s) - start )) s"

#!/usr/bin/env bash
# Installs a stairsense .deb into a throw-away copy of this machine's root
# (overlayfs over /, upper layer in tmpfs, inside a private mount namespace),
# boots systemd there with systemd-nspawn, and checks the real service:
#   - dpkg -i: user/group stairsense, /tmp/iceoryx2 and /var/lib/stairsense
#     modes, unit installed disabled;
#   - with sensors.replay set: `systemctl start` returns once READY=1 arrives,
#     the daemon runs under the sandbox (no capabilities, NoNewPrivs, seccomp)
#     and exits 0 (end of dump, or SIGTERM when the dump lasts long enough:
#     then STATUS= text and a stop within 1 s are checked too; the committed
#     dumps are too short for that, the slowed publisher below covers SIGTERM);
#   - without replay: exit 1 and Restart=on-failure restarts it;
#     with a config error: exit 2 and no restart (RestartPreventExitStatus=2);
#   - a probe started with the same unit settings (shell instead of the daemon):
#     /dev/shm and /tmp/iceoryx2 writable, / /tmp /etc read-only, /home hidden,
#     other processes hidden, sched_setscheduler and mlock not filtered, chown
#     filtered (EPERM), AF_PACKET refused, RT priority up to LimitRTPRIO when
#     the environment lets systemd raise that limit;
#   - iceoryx2 through the sandbox: the same unit settings running
#     `stairsense replay --speed 0.01` (publishing), and `stairsense listen` as
#     user stairsense outside the unit receives a health sample.
# Nothing on the host changes: the overlay's upper layer is discarded.
# Usage: packaging/boot-test.sh DEB [DUMP]   (DUMP: a dump to replay; default
# the first committed one, which is too short for the SIGTERM check)
# Exit: 0 ok, 1 a check failed, 77 the environment cannot run the test.
set -euo pipefail
deb=$(readlink -f "$1")
repo=$(cd "$(dirname "$0")/.." && pwd)
dump=${2:-}
if [ -z "$dump" ]; then
  for d in "$repo"/hw-mocks/dumps/*.mcap; do [ -f "$d" ] && { dump=$d; break; }; done
fi
dump=$(readlink -f "$dump")
[ -f "$deb" ] && [ -f "$dump" ] || { echo "boot-test: usage: $0 DEB [DUMP]" >&2; exit 1; }

skip() { echo "boot-test: cannot run here: $*" >&2; exit 77; }
[ "$(id -u)" -eq 0 ] || skip "needs root"
command -v systemd-nspawn >/dev/null 2>&1 || skip "systemd-nspawn missing (apt-get install systemd-container)"
unshare -m --propagation private true 2>/dev/null || skip "no mount namespaces"
grep -qw overlay /proc/filesystems || modprobe overlay 2>/dev/null || true
grep -qw overlay /proc/filesystems || skip "no overlayfs"

# Without a systemd host, nspawn --keep-unit makes "payload" and "supervisor"
# sub-cgroups of its own cgroup and leaves them behind: note which are new, and
# remove them (once empty) afterwards.
cg_dirs() {
  local mp rel
  awk '$3 == "cgroup2" || ($3 == "cgroup" && $4 ~ /name=systemd/) { print $3, $2 }' /proc/mounts |
    while read -r type mp; do
      if [ "$type" = cgroup2 ]; then rel=$(sed -n 's/^0:://p' /proc/self/cgroup)
      else rel=$(sed -n 's/^[0-9]*:name=systemd://p' /proc/self/cgroup); fi
      echo "$mp${rel%/}/payload"; echo "$mp${rel%/}/supervisor"
    done
}
new_cgroups=()
while read -r d; do [ -e "$d" ] || new_cgroups+=("$d"); done < <(cg_dirs)
t=$(mktemp -d /tmp/stairsense-boot-test.XXXXXX)
cleanup() {
  local d
  for d in "${new_cgroups[@]}"; do
    [ -d "$d" ] && find "$d" -depth -type d -exec rmdir {} + 2>/dev/null || true
  done
  rm -rf "$t"
}
trap cleanup EXIT
mkdir -p "$t/test/out"
cp "$deb" "$t/test/stairsense.deb"
chmod 755 "$t/test" "$t/test/out"
# The daemon (user stairsense) must be able to read it: link when it is
# world-readable already, else copy.
if [ "$(( 0$(stat -c %a "$dump") & 4 ))" -ne 0 ] && ln "$dump" "$t/test/dump.mcap" 2>/dev/null; then :; else
  cp "$dump" "$t/test/dump.mcap"; chmod 644 "$t/test/dump.mcap"
fi

cat > "$t/test/boot-test.service" <<'EOF'
[Unit]
Description=stairsense boot test
After=basic.target
[Service]
Type=oneshot
ExecStart=/bin/bash /test/inside.sh
ExecStopPost=/bin/systemctl poweroff --no-block
StandardOutput=file:/test/out/inside.log
StandardError=inherit
TimeoutStartSec=120
EOF

# ---- runs inside the container, as its boot unit ----
cat > "$t/test/inside.sh" <<'EOF'
exec 2>&1
r=/test/out/results
ok() { echo "ok $*" >> $r; }
bad() { echo "FAIL $*" >> $r; }
check() { local what=$1; shift; if "$@"; then ok "$what"; else bad "$what"; fi; }
show() { systemctl show -p "$2" --value "$1"; }

check "dpkg -i" dpkg -i /test/stairsense.deb
check "user stairsense" id stairsense
check "/tmp/iceoryx2 2770 root:stairsense" test "$(stat -c '%a %U %G' /tmp/iceoryx2)" = "2770 root stairsense"
check "/var/lib/stairsense 750 stairsense" test "$(stat -c '%a %U' /var/lib/stairsense)" = "750 stairsense"
check "unit installed disabled" test "$(systemctl is-enabled stairsense 2>&1)" = disabled
conf=/etc/stairsense/stairsense.toml
check "config is a conffile" grep -q "$conf" /var/lib/dpkg/info/stairsense.conffiles
cp -a $conf /test/out/orig.toml

# -- the daemon, replaying a dump --
sed -i 's|^#replay = .*|replay = "/test/dump.mcap"|' $conf
t0=$(date +%s%N)
check "systemctl start (READY=1)" systemctl start stairsense
echo "start took $(( ($(date +%s%N) - t0) / 1000000 )) ms" >> $r
pid=$(show stairsense MainPID)
if [ "$pid" != 0 ] && [ -r /proc/$pid/status ]; then
  check "daemon runs without capabilities" grep -q '^CapEff:[[:space:]]*0000000000000000$' /proc/$pid/status
  check "daemon has NoNewPrivs" grep -q '^NoNewPrivs:[[:space:]]*1$' /proc/$pid/status
  check "daemon is under seccomp" grep -q '^Seccomp:[[:space:]]*2$' /proc/$pid/status
  sleep 1.3
  if [ "$(show stairsense ActiveState)" = active ]; then
    check "STATUS= text" bash -c "systemctl show -p StatusText --value stairsense | grep -q 'frames published'"
    t0=$(date +%s%N)
    systemctl stop stairsense
    ms=$(( ($(date +%s%N) - t0) / 1000000 ))
    echo "stop took $ms ms" >> $r
    check "SIGTERM stop within 1 s" test "$ms" -lt 1000
  else
    echo "note: dump ended before the SIGTERM check" >> $r
  fi
else
  echo "note: dump ended before the process could be inspected" >> $r
fi
for i in $(seq 50); do [ "$(show stairsense ActiveState)" = inactive ] && break; sleep 0.1; done
check "daemon exited 0" test "$(show stairsense ExecMainStatus)/$(show stairsense Result)" = "0/success"
journalctl -u stairsense --no-pager -o cat > /test/out/daemon.log
check "journal: all sensors streaming" grep -q "all sensors streaming" /test/out/daemon.log

# -- a runtime failure (the dump is missing): exit 1, restarted --
printf '[sensors]\nreplay = "/nonexistent/missing.mcap"\n' > $conf
systemctl start stairsense
sleep 3
check "missing dump: exit 1 and restarted" test "$(show stairsense ExecMainStatus)" = 1 -a "$(show stairsense NRestarts)" -ge 1
systemctl stop stairsense; systemctl reset-failed stairsense

# -- no frame source at all is a config error: exit 2, not restarted --
cp /test/out/orig.toml $conf
systemctl start stairsense
sleep 3
check "no frame source: exit 2, no restart" test "$(show stairsense ExecMainStatus)/$(show stairsense NRestarts)" = "2/0"
systemctl stop stairsense; systemctl reset-failed stairsense

# -- config error: exit 2, not restarted --
printf '[pipeline]\nbogus = 1\n' > $conf
systemctl start stairsense
sleep 3
check "config error: exit 2, no restart" test "$(show stairsense ExecMainStatus)/$(show stairsense NRestarts)/$(show stairsense ActiveState)" = "2/0/failed"
cp /test/out/orig.toml $conf

# -- iceoryx2 across the sandbox: the same unit settings, replaying slowly
#    (`replay --speed`, publishing on), and a subscriber outside the unit
#    running as user stairsense (iceoryx2 allows only the creating user).
sed -e 's|^ExecStart=.*|ExecStart=/usr/bin/stairsense replay --speed 0.01 --prefix boottest/ /test/dump.mcap|' \
    /usr/lib/systemd/system/stairsense.service > /etc/systemd/system/stairsense-pub.service
systemctl daemon-reload
check "publisher unit started (READY=1)" systemctl start stairsense-pub
check "subscriber (user stairsense) receives health" timeout 20 runuser -u stairsense -- \
  /usr/bin/stairsense listen --prefix boottest/ --service health --count 1 --timeout-s 10 --json
if id nobody >/dev/null 2>&1; then
  if timeout 20 runuser -u nobody -g stairsense -- /usr/bin/stairsense listen --prefix boottest/ --service health \
      --count 1 --timeout-s 3 >/dev/null 2>&1; then
    echo "note: a subscriber of another user in group stairsense received data too" >> $r
  else
    echo "note: a subscriber of another user (group stairsense) gets nothing: iceoryx2 is per-user, as documented" >> $r
  fi
fi
if [ "$(show stairsense-pub ActiveState)" = active ]; then
  t0=$(date +%s%N)
  systemctl stop stairsense-pub
  ms=$(( ($(date +%s%N) - t0) / 1000000 ))
  echo "publisher stop took $ms ms" >> $r
  check "publisher: SIGTERM stop within 1 s" test "$ms" -lt 1000
else
  echo "note: publisher ended before the SIGTERM check" >> $r
fi
check "publisher exited 0" test "$(show stairsense-pub ExecMainStatus)/$(show stairsense-pub Result)" = "0/success"
journalctl -u stairsense-pub --no-pager -o cat > /test/out/publisher.log

# -- probe: same sandbox, a shell --
sed -e 's|^ExecStart=.*|ExecStart=/bin/bash /test/probe.sh|' -e 's|^Type=notify|Type=oneshot|' \
    -e 's|^WatchdogSec=.*||' -e 's|^NotifyAccess=.*||' /usr/lib/systemd/system/stairsense.service \
    > /etc/systemd/system/stairsense-probe.service
printf '[Service]\nStandardOutput=file:/test/out/probe.log\nStandardError=inherit\n' >> /etc/systemd/system/stairsense-probe.service
systemctl daemon-reload
check "probe ran" systemctl start stairsense-probe
cat /test/out/probe.log >> $r
echo done >> $r
EOF

cat > "$t/test/probe.sh" <<'EOF'
exec 2>&1
ok() { echo "ok probe: $*"; }
bad() { echo "FAIL probe: $*"; }
t() { local what=$1; shift; if "$@" >/dev/null 2>&1; then ok "$what"; else bad "$what"; fi; }
n() { local what=$1; shift; if "$@" >/dev/null 2>&1; then bad "$what"; else ok "$what"; fi; }
t "/dev/shm writable" sh -c 'touch /dev/shm/ss-probe && rm /dev/shm/ss-probe'
t "/tmp/iceoryx2 writable" sh -c 'touch /tmp/iceoryx2/ss-probe && rm /tmp/iceoryx2/ss-probe'
t "/var/lib/stairsense writable" sh -c 'touch /var/lib/stairsense/ss-probe && rm /var/lib/stairsense/ss-probe'
n "/tmp read-only" touch /tmp/ss-probe
n "/etc read-only" touch /etc/stairsense/ss-probe
n "/usr read-only" touch /usr/ss-probe
n "/home hidden" ls /home
t "/dev/null usable" sh -c 'echo x > /dev/null'
t "only own processes in /proc" test "$(ls /proc | grep -cE '^[0-9]+$')" -lt 10
t "groups include stairsense" sh -c 'id -Gn | grep -qw stairsense'
t "sched_setscheduler allowed (SCHED_BATCH)" chrt -b 0 true
rt=$(awk '/Max realtime priority/ {print $4}' /proc/self/limits)
if [ "$rt" = 45 ]; then
  t "SCHED_FIFO 40 allowed (LimitRTPRIO=45)" chrt -f 40 true
  n "SCHED_FIFO 46 refused" chrt -f 46 true
else
  echo "note probe: RLIMIT_RTPRIO is $rt here, not 45: this environment keeps systemd from raising it; SCHED_FIFO not checked"
fi
nice_lim=$(awk '/Max nice priority/ {print $4}' /proc/self/limits)
if [ "$nice_lim" = 1 ]; then
  t "SCHED_IDLE back to SCHED_OTHER at nice 19 (LimitNICE=+19)" sh -c 'chrt -i -p 0 $$ && renice -n 19 -p $$ && chrt -o -p 0 $$'
  n "nice 18 refused" sh -c 'renice -n 19 -p $$ && renice -n 18 -p $$'
else
  echo "note probe: RLIMIT_NICE is $nice_lim here, not 1: SCHED_IDLE lift not checked"
fi
echo "note probe: RLIMIT_MEMLOCK $(awk '/Max locked memory/ {print $4}' /proc/self/limits) bytes (unit: 1 GiB)"
if command -v python3 >/dev/null 2>&1; then
  python3 - <<'PY'
import ctypes, errno, os, socket
libc = ctypes.CDLL(None, use_errno=True)
buf = ctypes.create_string_buffer(1 << 20)
r = libc.mlock(buf, 1 << 20)
print(("ok" if r == 0 else "FAIL") + " probe: mlock 1 MiB" + ("" if r == 0 else " " + errno.errorcode[ctypes.get_errno()]))
open("/var/lib/stairsense/ss-probe", "w").close()
try:
    os.chown("/var/lib/stairsense/ss-probe", os.getuid(), os.getgid()); print("FAIL probe: chown not filtered")
except PermissionError:
    print("ok probe: chown filtered (EPERM)")
os.unlink("/var/lib/stairsense/ss-probe")
for fam, typ, proto, want in (("AF_UNIX", socket.SOCK_DGRAM, 0, True), ("AF_NETLINK", socket.SOCK_RAW, 15, True),
                              ("AF_INET", socket.SOCK_DGRAM, 0, True), ("AF_INET6", socket.SOCK_DGRAM, 0, True),
                              ("AF_PACKET", socket.SOCK_DGRAM, 0, False)):
    try:
        socket.socket(getattr(socket, fam), typ, proto).close(); got = True
    except OSError:
        got = False
    print(("ok" if got == want else "FAIL") + f" probe: socket {fam} {'allowed' if want else 'refused'}")
PY
else
  echo "note probe: no python3: mlock, chown and socket checks skipped"
fi
EOF

# ---- boot ----
cat > "$t/boot.sh" <<EOF
set -e
mount --make-rprivate /
mkdir -p "$t/ov"
mount -t tmpfs tmpfs "$t/ov"
mkdir -p "$t/ov/upper" "$t/ov/work" "$t/ov/root"
mount -t overlay overlay -o lowerdir=/,upperdir="$t/ov/upper",workdir="$t/ov/work" "$t/ov/root"
# CAP_IPC_LOCK: without it nspawn's own seccomp filter refuses mlock() to the
# whole container, which would hide what the unit itself allows.
exec timeout 170 systemd-nspawn -q -D "$t/ov/root" --register=no --keep-unit --link-journal=no \
  --private-network --capability=CAP_IPC_LOCK --bind="$t/test":/test \
  --bind-ro="$t/test/boot-test.service":/etc/systemd/system/stairsense-boot-test.service \
  -b systemd.unit=stairsense-boot-test.service
EOF
if ! unshare -m bash "$t/boot.sh" > "$t/console.log" 2>&1; then
  if [ ! -s "$t/test/out/results" ]; then
    tail -20 "$t/console.log" >&2
    skip "the container did not boot"
  fi
fi
res=$t/test/out/results
[ -s "$res" ] || { tail -20 "$t/console.log" >&2; skip "the container produced no results"; }
if grep -q '^FAIL' "$res" || ! grep -qx 'done' "$res"; then
  cat "$res" >&2
  echo "--- inside.log" >&2; tail -30 "$t/test/out/inside.log" >&2 || true
  echo "--- daemon.log" >&2; tail -10 "$t/test/out/daemon.log" >&2 || true
  echo "boot-test: FAIL" >&2
  exit 1
fi
[ -n "${STAIRSENSE_BOOT_TEST_VERBOSE:-}" ] && cat "$res"
notes=$(grep -c '^note' "$res" || true)
echo "boot-test: $(grep -c '^ok' "$res") checks passed in a booted container ($notes notes: $(grep '^note' "$res" | sed 's/^note[^:]*: //' | cut -c1-60 | paste -sd';' -))"

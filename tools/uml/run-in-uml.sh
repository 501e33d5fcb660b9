#!/usr/bin/env bash
# run-in-uml.sh [-v] [--] COMMAND [ARG...]
#
# Runs COMMAND inside a user-mode Linux guest that has real kernel SocketCAN (can, can-raw, can-bcm, vcan
# loaded; vcan0 up), for hosts and CI whose own kernel has no CAN. The guest's root is the host's "/"
# (hostfs), so the command sees this checkout, its .venv and the current directory and environment;
# stdin is /dev/null, stdout/stderr are streamed back. Exit status: the command's; 124 on timeout; 125
# when UML itself failed (the run directory with kernel.log is kept and named).
#
# Needs: x86_64 Linux, Debian's `user-mode-linux` (apt-get install user-mode-linux), gcc the first time
# (builds the ptrace shim and the guest helper from the .c files beside this script), ptrace allowed.
# Facts it is built on (measured on a 2-vCPU VM of this project's CI kind):
# - Debian's UML 6.1 assumes a 2696-byte XSAVE area; an AVX-512/AMX host has 11008 bytes and UML panics at
#   its first process ("ptrace set fp regs failed, errno = 14"): xstate_shim.c widens those calls.
# - Pinning UML to one host CPU makes each trapped guest syscall about 8x cheaper (no cross-CPU wake-ups).
# - Boot and teardown add about 1.5 s. A 1 ms loop inside is late by ~0.2 ms median, ~2.4 ms p99, so
#   real-time tests in the guest use relaxed freshness timeouts.
#
# - UML 6.1 gives guest processes no working vDSO: each clock_gettime() is a trapped system call (10-30 us),
#   and a Python 1 kHz loop with python-can reads the clock ~14 times per tick, so two such loops saturate
#   the guest CPU. The command runs with fastclock.c preloaded (CLOCK_MONOTONIC/REALTIME from the TSC,
#   re-anchored on the kernel's clock every 20 ms; see its header); UML_FASTCLOCK=0 turns it off.
# Knobs (environment): UML_TIMEOUT=600 (s), UML_MEM=1024M, UML_MEMDIR=/dev/shm (tmpfs for guest RAM),
# UML_VCAN="vcan0" (interfaces to create), UML_CPU=auto|N|none (pinning; auto: the idlest allowed CPU),
# UML_NICE=-10 (as root; 0 keeps the caller's), UML_KERNEL=/usr/bin/linux.uml,
# UML_CACHE=~/.cache/openboom-uml, UML_KEEP=0 (1 keeps the run dir), UML_VERBOSE=0 (1 or -v: timings),
# UML_FASTCLOCK=1 (0: every clock read is a guest system call; also off without constant_tsc nonstop_tsc).
set -uo pipefail
me=run-in-uml
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
die() { echo "$me: $*" >&2; exit 125; }

verbose=${UML_VERBOSE:-0}
while [ $# -gt 0 ]; do
  case $1 in
    -v) verbose=1; shift ;;
    -h|--help) sed -n '2,/^set -uo/{/^set -uo/d;s/^# \{0,1\}//;p}' "$0"; exit 0 ;;
    --) shift; break ;;
    *) break ;;
  esac
done
[ $# -gt 0 ] || die "usage: $0 [-v] [--] COMMAND [ARG...]"

KERNEL=${UML_KERNEL:-/usr/bin/linux.uml}
MEM=${UML_MEM:-1024M}
MEMDIR=${UML_MEMDIR:-/dev/shm}
TMO=${UML_TIMEOUT:-600}
VCANS=${UML_VCAN-vcan0}
CACHE=${UML_CACHE:-${XDG_CACHE_HOME:-${HOME:-/tmp}/.cache}/openboom-uml}
GUEST_PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin

# ---- prerequisites
[ "$(uname -s)/$(uname -m)" = Linux/x86_64 ] || die "needs x86_64 Linux"
[ -x "$KERNEL" ] || die "no UML kernel at $KERNEL: apt-get install user-mode-linux"
kver=$("$KERNEL" --version 2>/dev/null) || die "$KERNEL --version failed"
MODDIR=${UML_MODDIR:-/usr/lib/uml/modules/$kver}
mods=()
for m in net/can/can.ko net/can/can-raw.ko net/can/can-bcm.ko drivers/net/can/dev/can-dev.ko drivers/net/can/vcan.ko; do
  [ -r "$MODDIR/kernel/$m" ] || die "missing UML module $MODDIR/kernel/$m"
  mods+=("$MODDIR/kernel/$m")
done
for t in bash mount timeout env stty ip; do PATH=$GUEST_PATH command -v "$t" >/dev/null || die "guest needs $t"; done
[[ $TMO =~ ^[0-9]+$ ]] || die "UML_TIMEOUT must be whole seconds, not '$TMO'"
pin=()
cpu=${UML_CPU:-auto}
if [ "$cpu" != none ]; then
  command -v taskset >/dev/null || die "needs taskset (util-linux), or UML_CPU=none"
  if [ "$cpu" = auto ]; then
    # the allowed CPU that was idlest over the last 0.3 s (another job busy on the pinned CPU halves the
    # guest's speed), the last allowed one when that cannot be read
    allowed=$(taskset -cp $$ 2>/dev/null | awk -F': ' '{print $2}')
    snap() { awk '/^cpu[0-9]/ {print substr($1, 4), $5 + $6}' /proc/stat; }
    a=$(snap); sleep 0.3; b=$(snap)
    cpu=$(awk -v allowed="$allowed" 'BEGIN { n = split(allowed, r, ","); for (i = 1; i <= n; i++) {
             if (split(r[i], ab, "-") == 2) { for (c = ab[1]; c <= ab[2]; c++) ok[c] = 1 } else ok[r[i]] = 1 } }
           NR == FNR { idle0[$1] = $2; next }
           ($1 in ok) && (best == "" || $2 - idle0[$1] >= most) { best = $1; most = $2 - idle0[$1] }
           END { print best }' <(echo "$a") <(echo "$b"))
    if ! [[ $cpu =~ ^[0-9]+$ ]]; then cpu=$(awk '/^Cpus_allowed_list:/ {print $2}' /proc/self/status); cpu=${cpu##*[,-]}; fi
  fi
  [[ $cpu =~ ^[0-9]+$ ]] || die "UML_CPU must be a CPU number, auto or none"
  pin=(taskset -c "$cpu")
fi
# Priority: as root, the guest runs at nice UML_NICE (default -10) so that ordinary jobs sharing its host CPU
# take less of it: every guest process and its 1 ms loop share that one CPU. Elsewhere the caller's nice.
prio=()
nicev=${UML_NICE:--10}
[[ $nicev =~ ^-?[0-9]+$ ]] || die "UML_NICE must be a whole number, not '$nicev'"
if [ "$(id -u)" = 0 ] && [ "$nicev" != 0 ]; then prio=(nice -n "$nicev"); fi
if [ -r /proc/sys/kernel/yama/ptrace_scope ] && [ "$(cat /proc/sys/kernel/yama/ptrace_scope)" -ge 3 ]; then
  die "ptrace is disabled (kernel.yama.ptrace_scope=3); UML needs it"
fi
[ -d "$MEMDIR" ] && [ -w "$MEMDIR" ] || die "UML_MEMDIR=$MEMDIR is not a writable directory"

# ---- shim and helper, built once per source version
hash=$(cat "$here/xstate_shim.c" "$here/umlhelper.c" "$here/fastclock.c" | sha256sum | cut -c1-12)
shim=$CACHE/xstate_shim-$hash.so
helper=$CACHE/umlhelper-$hash
fastclock=$CACHE/fastclock-$hash.so
if [ ! -f "$shim" ] || [ ! -x "$helper" ] || [ ! -f "$fastclock" ]; then
  command -v gcc >/dev/null || die "needs gcc once to build the ptrace shim"
  mkdir -p "$CACHE" || die "cannot create $CACHE"
  b=$(mktemp -d "$CACHE/build.XXXXXX") || die "mktemp in $CACHE failed"
  gcc -O2 -Wall -shared -fPIC -o "$b/shim.so" "$here/xstate_shim.c" -ldl >&2 &&
    gcc -O2 -Wall -o "$b/helper" "$here/umlhelper.c" >&2 &&
    gcc -O2 -Wall -shared -fPIC -o "$b/fastclock.so" "$here/fastclock.c" -lpthread >&2 ||
    { rm -rf "$b"; die "building the shim failed"; }
  mv -f "$b/shim.so" "$shim" && mv -f "$b/helper" "$helper" && mv -f "$b/fastclock.so" "$fastclock"  # rename: parallel runs are safe
  rm -rf "$b"
fi
preload=
if [ "${UML_FASTCLOCK:-1}" = 1 ] && grep -qw constant_tsc /proc/cpuinfo && grep -qw nonstop_tsc /proc/cpuinfo; then
  preload=$fastclock
fi

# ---- the run directory: command, environment, guest init
R=$(mktemp -d "${TMPDIR:-/tmp}/uml-run.XXXXXX") || die "mktemp failed"
chmod 755 "$R"
printf '%s\0' "$@" >"$R/argv0"
# the host CPU the guest got (see the sampler below), for the real-time tests inside: a file on hostfs
export UML_HOST_CPU_FILE="$R/host_cpu"
env -0 >"$R/env0"
printf '%s' "$PWD" >"$R/cwd"
{
  printf 'HELPER=%q\n' "$helper"
  printf 'MODS=('; printf '%q ' "${mods[@]}"; printf ')\n'
  printf 'VCANS=%q\nCMD_TIMEOUT=%q\nPRELOAD=%q\n' "$VCANS" "$TMO" "$preload"
} >"$R/conf"
cat >"$R/init" <<'EOF_INIT'
#!/bin/bash
# pid 1 of the guest. Its own output goes to the kernel console (kernel.log on the host); the command's
# stdout/stderr go through fifos to /dev/tty1 and /dev/tty2, which the host streams back.
R=${0%/*}
export PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
. "$R/conf"
stamp() { read -r up _ </proc/uptime; echo "$1 $EPOCHREALTIME" >>"$R/times"; }
result() { echo "$1" >"$R/rc.tmp" && mv -f "$R/rc.tmp" "$R/rc"; "$HELPER" poweroff; }
fail() { echo "run-in-uml (guest): $*" >/dev/tty2; result 125; }
mount -t proc proc /proc || fail "mount /proc failed"
stamp init
mount -t sysfs sysfs /sys || fail "mount /sys failed"
mkdir -p /dev/pts /dev/shm
mount -t devpts -o gid=5,mode=620,ptmxmode=666 devpts /dev/pts || fail "mount devpts failed"
mount -t tmpfs -o mode=1777,nosuid,nodev tmpfs /dev/shm || fail "mount /dev/shm failed"
for l in fd:/proc/self/fd stdin:/proc/self/fd/0 stdout:/proc/self/fd/1 stderr:/proc/self/fd/2; do
  [ -e "/dev/${l%%:*}" ] || ln -s "${l#*:}" "/dev/${l%%:*}"
done
stty -F /dev/tty1 raw -echo && stty -F /dev/tty2 raw -echo || fail "stty on the guest ttys failed"
ip link set lo up || fail "ip link set lo up failed"
"$HELPER" insmod "${MODS[@]}" || fail "loading the CAN modules failed"
for i in $VCANS; do ip link add dev "$i" type vcan && ip link set up "$i" || fail "creating $i failed"; done
mapfile -d '' argv <"$R/argv0"
mapfile -d '' envv <"$R/env0"
cd "$(<"$R/cwd")" || fail "cannot cd to the caller's directory"
mkdir -p /dev/.uml && mkfifo /dev/.uml/out /dev/.uml/err || fail "mkfifo failed"
cat /dev/.uml/out >/dev/tty1 & c1=$!
cat /dev/.uml/err >/dev/tty2 & c2=$!
stamp cmd_start
[ -n "$PRELOAD" ] && envv+=("LD_PRELOAD=$PRELOAD")  # the last LD_PRELOAD= of env -i wins
timeout -k 5 "$CMD_TIMEOUT" env -i -- "${envv[@]}" "${argv[@]}" </dev/null >/dev/.uml/out 2>/dev/.uml/err
rc=$?
stamp cmd_end
for _ in $(seq 50); do kill -0 $c1 2>/dev/null || kill -0 $c2 2>/dev/null || break; sleep 0.1; done
kill $c1 $c2 2>/dev/null
[ "$rc" = 124 ] && echo "run-in-uml (guest): command timed out after ${CMD_TIMEOUT}s" >/dev/tty2
"$HELPER" drain /dev/tty1 /dev/tty2
result "$rc"
EOF_INIT
chmod 755 "$R/init"
mkfifo "$R/out" "$R/err" || die "mkfifo failed"

# ---- boot
cat "$R/out" & cat_out=$!
cat "$R/err" >&2 & cat_err=$!
t0=$EPOCHREALTIME
LD_PRELOAD=$shim TMPDIR=$MEMDIR "${prio[@]}" "${pin[@]}" timeout -k 10 $((TMO + 60)) \
  "$KERNEL" mem="$MEM" rootfstype=hostfs rootflags=/ rw init="$R/init" \
  umid=u uml_dir="$R" con=null ssl=null con0=null,fd:4 con1=null,fd:5 con2=null,fd:6 \
  4>>"$R/kernel.log" 5>"$R/out" 6>"$R/err" </dev/null >>"$R/kernel.log" 2>&1 &
grp=$!
# Every 0.5 s: "<host CPU s> <wall s>" of the whole guest (every host process under UML's, cumulative since
# boot). Inside the guest a process's CPU time counts the host's preemption too (the guest cannot see it),
# so a test reads this to tell a guest the host starved from a tick that does not fit (tests/rt_diagnosis.py).
(
  tick=$(getconf CLK_TCK)
  while kill -0 "$grp" 2>/dev/null; do
    awk -v root="$grp" -v tick="$tick" -v t0="$t0" -v now="$EPOCHREALTIME" '
      FNR == 1 { split($0, a, ") "); split(a[2], f, " "); pid = FILENAME; sub("/proc/", "", pid); sub("/stat", "", pid)
                 ppid[pid] = f[2]; cpu[pid] = f[12] + f[13] + f[14] + f[15] }
      END { keep[root] = 1; do { more = 0; for (p in ppid) if (!(p in keep) && (ppid[p] in keep)) { keep[p] = 1; more = 1 } } while (more)
            s = 0; for (p in keep) s += cpu[p]; printf "%.2f %.3f\n", s / tick, now - t0 }' /proc/[0-9]*/stat 2>/dev/null \
      >"$R/host_cpu.tmp" && mv -f "$R/host_cpu.tmp" "$R/host_cpu"
    sleep 0.5
  done
) &
sampler=$!
interrupted=
trap 'interrupted=1; kill -TERM -- -$grp 2>/dev/null' INT TERM HUP
while :; do
  wait "$grp" 2>/dev/null; urc=$?
  kill -0 "$grp" 2>/dev/null || break  # wait also returns on a trapped signal
done
trap - INT TERM HUP
kill -KILL -- -"$grp" 2>/dev/null  # UML's helper processes can outlive it
kill "$sampler" 2>/dev/null
wait "$cat_out" "$cat_err" "$sampler" 2>/dev/null
t1=$EPOCHREALTIME

keep=${UML_KEEP:-0}
if [ -n "$interrupted" ]; then echo "$me: interrupted" >&2; rc=130; keep=1
elif [ -s "$R/rc" ]; then rc=$(<"$R/rc"); [ "$rc" = 125 ] && keep=1
elif [ "$urc" = 124 ] || [ "$urc" = 137 ]; then echo "$me: UML killed after $((TMO + 60)) s" >&2; rc=124; keep=1
else
  echo "$me: UML exited ($urc) without a result; kernel log tail:" >&2
  grep -v '^ \[<' "$R/kernel.log" | tail -n 25 >&2; rc=125; keep=1
fi
if [ "$verbose" = 1 ] && [ -s "$R/times" ]; then
  awk -v t0="$t0" -v t1="$t1" '{ t[$1] = $2 } END {
    printf "run-in-uml: boot %.2fs, command %.2fs, total %.2fs\n", t["init"] - t0, t["cmd_end"] - t["cmd_start"], t1 - t0 }' "$R/times" >&2
  echo "run-in-uml: host CPU ${cpu:-any}, nice ${prio[2]:-unchanged}" >&2
fi
if [ "$keep" = 1 ]; then echo "$me: run dir kept: $R" >&2; else rm -rf "$R"; fi
exit "$rc"

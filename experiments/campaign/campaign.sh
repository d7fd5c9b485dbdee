#!/usr/bin/env bash
# The reading issue's campaign (issue 32): Table I twins run until their outcome is decided, from an
# installed copy of a commit, niced, one queue per core; the job folders are kept in
# experiments/campaign/jobs/ so that a later session, on any machine, resumes them.
#
#   experiments/campaign/campaign.sh start   # install HEAD into $WORK, copy the kept jobs there, start both queues
#   experiments/campaign/campaign.sh pause | cont | stop    # SIGSTOP / SIGCONT / end the queues (jobs resume later)
#   experiments/campaign/campaign.sh sync    # copy the jobs' files back into experiments/campaign/jobs/ (queues paused meanwhile)
#   experiments/campaign/campaign.sh status  # where every job stands (revolutions, decided, why)
#
# The queues (edit QUEUE1/QUEUE2 to change what runs next) use `jaxgran reproduce --job RUN:SEED`, so a
# finished job is skipped and an interrupted one resumes from its last checkpoint (every 5 revolutions).
set -euo pipefail
REPO="$(cd "$(dirname "$0")/../.." && pwd)"
WORK="${JAXGRAN_CAMPAIGN_WORK:-$HOME/.cache/jaxgran-campaign}"
JOBS="$REPO/experiments/campaign/jobs"
SET=(--set run.snapshot_every=10 --set run.checkpoint_every=5)
# queue 1: the coarsening rows until decided (issue 32 item 4's order)
QUEUE1=(--until-decided --job K:1 --job K:0 --job B:1 --job E:2 --job J:1 --job R:1)
# queue 2: the Froude-matched twins of B, C, J, E (item 3), 150 revolutions each, two seeds
QUEUE2=(--twin froude --max-revolutions 150 --job E:0 --job E:1 --job J:0 --job J:1 --job B:0 --job C:0 --job B:1 --job C:1)

pids() { pgrep -f "jaxgran-campaign-queue" || true; }

case "${1:-status}" in
start)
  rev=$(git -C "$REPO" rev-parse --short HEAD)
  src="$WORK/src-$rev"
  if [ ! -x "$WORK/venv-$rev/bin/jaxgran" ]; then
    mkdir -p "$src"
    git -C "$REPO" archive HEAD | tar -x -C "$src"
    python3 -m venv "$WORK/venv-$rev"
    "$WORK/venv-$rev/bin/pip" install -q "$src"
  fi
  mkdir -p "$WORK/jobs" "$WORK/logs"
  [ -d "$JOBS" ] && cp -an "$JOBS/." "$WORK/jobs/"          # the kept jobs (never over newer files)
  cd "$src"
  for q in 1 2; do
    cores=$((q - 1))
    [ "$(nproc)" -lt 2 ] && cores=0
    if [ $q = 1 ]; then args=("${QUEUE1[@]}"); else args=("${QUEUE2[@]}"); fi
    JAXGRAN_NATIVE_THREADS=1 nohup taskset -c $cores nice -n 10 \
      "$WORK/venv-$rev/bin/python" -c "import sys; sys.argv[0] = 'jaxgran-campaign-queue'; from jaxgran.cli import console; sys.exit(console())" \
      reproduce --quiet --out "$WORK/jobs" --experiments "$src/experiments" "${SET[@]}" "${args[@]}" \
      >> "$WORK/logs/queue$q.log" 2>&1 &
  done
  echo "campaign: two queues started from $rev; logs in $WORK/logs" ;;
pause) for p in $(pids); do kill -STOP "$p"; done ;;
cont) for p in $(pids); do kill -CONT "$p"; done ;;
stop) for p in $(pids); do kill -TERM "$p"; done ;;
sync)
  "$0" pause
  mkdir -p "$JOBS"
  (cd "$WORK/jobs" && find . -type f ! -name '.*.lock' ! -name '*.tmp' ! -name '*.tmp.*' -print0 |
     while IFS= read -r -d '' f; do
       if [ ! -e "$JOBS/$f" ] || ! cmp -s "$f" "$JOBS/$f"; then mkdir -p "$JOBS/$(dirname "$f")"; cp -p "$f" "$JOBS/$f"; fi
     done)
  "$0" cont
  echo "campaign: jobs copied into $JOBS" ;;
status)
  py=$(ls -d "$WORK"/venv-*/bin/python 2>/dev/null | tail -1)
  py=${py:-python3}
  for d in "$WORK"/jobs/*/s* "$JOBS"/*/s*; do
    [ -f "$d/run.h5" ] || continue
    echo "$d: $("$py" - "$d" <<'PY'
import json, sys, pathlib
d = pathlib.Path(sys.argv[1])
r = json.loads((d / "decided.json").read_text()) if (d / "decided.json").exists() else None
if r:
    print(f"{r['revolutions']:.0f} of {r['paper_revolutions']:.0f} rev, {'decided' if r['decided'] else 'undecided'}: {r['why']}")
else:
    try:
        from jaxgran import io
        rev = io.read_run(d, checkpoint=False, snapshots=False)["series"]["revolutions"]
        print(f"{float(rev[-1]):.0f} rev (no reading: not an --until-decided job, or none yet)")
    except Exception as e:
        print(f"unreadable right now ({type(e).__name__})")
PY
)"
  done ;;
*) echo "usage: $0 start|pause|cont|stop|sync|status" >&2; exit 2 ;;
esac

#!/usr/bin/env bash
# The reading issue's campaign (issue 32): Table I twins run until their outcome is decided, from an
# installed copy of a commit, niced, one queue per core; the job folders are kept in
# experiments/campaign/jobs/ so that a later session, on any machine, resumes them.
#
#   experiments/campaign/campaign.sh start [REV]   # install REV (default HEAD) into $WORK once, copy the kept jobs there, start both queues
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
SIZES="$REPO/experiments/campaign/sizes"   # runs at other sizes (queue items "size ..."), kept the same way
# Each queue is a list of `jaxgran reproduce` invocations run one after another on one core; a finished
# job is skipped, an interrupted one resumes.  Since 2026-12-21 the study's twin is the Froude-matched one
# (docs/reproduction.md, 'What the twin's scaling changes'): every job still to come is `--twin froude`,
# two seeds per row, until decided or 300 revolutions (so that every row gets both seeds before any one
# row runs long).  Queue 1: the coarsening rows (issue 32 item 4's order), then the fixed-Omega K seed 1
# continued (718 revolutions so far).  Queue 2: the other mixed rows of claims 1-4 (M, N are M's seeds 0
# and 1), with the presegregated rows of claim 5 (U, T, V) after the high-fill ones, A and L last.
# Since session 13 (2026-12-21) queue 1 also takes P, S and L after K's Froude-matched seeds, before the long
# fixed-Omega K seed 1 (about 10 hours to its 2,960 revolutions), so that both cores work on the rows still
# missing their two seeds; a job is in one queue only (two runners of one job would collide on its lock).
# Since session 15 (2026-12-21) each queue then lifts the 300-revolution cap to 600 for its own Froude jobs
# still undecided at 300: queue 1 for E seed 1 (claim 4) and L's two seeds, before the fixed-Omega K seed 1,
# which no claim is judged on any more; queue 2 for C and A, then U's two seeds (claim 5), H seed 1 (claim 3)
# and M seed 0 (claim 4).  "One queue only" counts the jobs a queue merely skips too: before 5ec8672 a
# `jaxgran reproduce` process held the lock of every job it had opened until it exited, so a job listed in both
# queues stopped the second queue with a lock error (it did, in session 15, when U seed 0 was in both); since
# then each job's lock is released when the job is done, but a job running in one queue still stops the other.
# Since session 16 (2026-12-21) U's two seeds, H seed 1 and M seed 0 moved from queue 2's 600-revolution item to
# queue 1's (queue 1 had finished L and was left with the fixed-Omega K seed 1, on which no claim is judged), so
# both cores work on rows that keep a claim from 'reproduced'; K seed 1 runs last.
# Since session 17 (2026-12-21) the queues hold only what still runs: every item above had finished (its
# jobs decided or at its cap), and an item that merely skips a job still takes the job's lock for a moment,
# which stops the other queue if that queue is running it.  The lists run until session 16 were:
#   QUEUE1=(
#     "--twin froude --until-decided --max-revolutions 300 --job R:0 --job R:1 --job E:2 --job J:0 --job J:1 --job B:0 --job B:1 --job E:0 --job E:1 --job K:0 --job K:1 --job P:0 --job P:1 --job S:0 --job S:1 --job L:0 --job L:1"
#     "--twin froude --until-decided --max-revolutions 600 --job E:1 --job L:0 --job L:1"
#     "--twin froude --until-decided --max-revolutions 600 --job U:0 --job U:1 --job H:1 --job M:0"
#     "--until-decided --job K:1"
#   )
#   QUEUE2=(
#     "--twin froude --until-decided --max-revolutions 300 --job D:0 --job D:1 --job H:0 --job H:1 --job M:0 --job M:1 --job I:0 --job I:1 --job O:0 --job O:1 --job U:0 --job U:1 --job T:0 --job T:1 --job V:0 --job V:1 --job Q:0 --job Q:1 --job C:0 --job C:1 --job A:0 --job A:1"
#     "--twin froude --until-decided --max-revolutions 600 --job C:0 --job C:1 --job A:0 --job A:1"
#   )
# Session 17: H seed 1 to the paper's 730 revolutions (claim 3's last undecided run); then the coarsening rows
# that the band rule on log-revolutions (outcomes.latter_half_since, 2026-12-21) no longer calls decided, with
# the cap lifted to 1200: K seed 0 and B seed 0 (7,200 particles) and E seed 1 (row F) in queue 1, J's two seeds,
# R seed 0 and C seed 1 in queue 2 after U's two seeds (claim 5, mixed but undecided at 600); M seed 0 (claim 4)
# in queue 1. Then claim 4's rows that the rules call decided without a fall, each continued to 600 revolutions
# past the rule (`--set run.revolutions=600`, no --until-decided), so that the physics, not the rule, shows
# whether they coarsen later, as the fixed-Omega K seed 1 did (10 bands to 257, 8 by 777): E seed 2 (row G),
# J seed 0, P's two seeds and R seed 1 in queue 2, before L's two seeds (claim 1, already reproduced); the
# full-size E (`size NAME CONFIG REVOLUTIONS`: `jaxgran run experiments/CONFIG` into $WORK/sizes/NAME/s0 (E_full: the page's name for it), resumed
# when it has a checkpoint) to 450 revolutions, where its S_r, falling at 200, would reach zero, and the
# Froude-matched K and B seeds 1 to 600, in queue 1. Those lists (session 17) were:
#   QUEUE1=("--twin froude --until-decided --max-revolutions 730 --job H:1"
#           "--twin froude --until-decided --max-revolutions 1200 --job K:0 --job B:0 --job E:1 --job M:0"
#           "size E_full E.toml 450" "--twin froude --set run.revolutions=600 --job K:1 --job B:1")
#   QUEUE2=("--twin froude --until-decided --max-revolutions 1200 --job U:0 --job U:1 --job J:0 --job J:1 --job R:0 --job C:1"
#           "--twin froude --set run.revolutions=600 --job E:2 --job J:0 --job P:0 --job P:1 --job R:1"
#           "--twin froude --until-decided --max-revolutions 1200 --job L:0 --job L:1")
# Session 18: H s1, K s0, B s0, J, U and R s0 (at its cap) are done. What is left is ordered by what it decides
# per revolution: C seed 1 (claim 1; its 5 bands would hold long enough by about 540), then claim 4's rows that
# the rules call decided without a fall, to 600 past the rule (K s1, B s1, J s0 in queue 1; R s1, E s2, P s0,
# P s1 in queue 2); the full-size E; then the runs whose count changed late (E s1 = row F since 186, M s0 since
# 585), which the log-time rule decides only at the paper's length (their caps: 1310 and 1200), and L's seeds.
# C seed 1 fell from 5 bands to 3 at revolution 361 (seen at 400), so it too is decided only at the paper's
# 1,800: it moved behind queue 1's continuations, which it would otherwise hold for 800 revolutions.
# Session 19: B seed 1, continued past the rule, fell from 10 bands to 8 at revolution 489 (two big bands merged):
# the band rule had called it decided at 315, so it goes on to the paper's 2,630 (under the log-time rule a count
# that changed at 489 is decided only there), before C seed 1: claim 4's coarsening is the paper's run B story.
QUEUE1=(
  "--twin froude --set run.revolutions=600 --job K:1 --job B:1 --job J:0"
  "--twin froude --until-decided --max-revolutions 2630 --job B:1"
  "--twin froude --until-decided --max-revolutions 1200 --job C:1"
  "--twin froude --until-decided --max-revolutions 1310 --job E:1"
)
QUEUE2=(
  "--twin froude --set run.revolutions=600 --job R:1 --job E:2 --job P:0 --job P:1"
  "size E_full E.toml 450"
  "--twin froude --until-decided --max-revolutions 1200 --job M:0 --job L:0 --job L:1"
)

pids() { pgrep -f "jaxgran-campaign-(queue|loop)" || true; }

case "${1:-status}" in
start)
  # campaign.sh start [REV]: REV (default HEAD) is installed once; an installed copy is reused as it is
  rev=$(git -C "$REPO" rev-parse --short "${2:-HEAD}")
  src="$WORK/src-$rev"
  if [ ! -x "$WORK/venv-$rev/bin/jaxgran" ]; then
    mkdir -p "$src"
    git -C "$REPO" archive "$rev" | tar -x -C "$src"
    python3 -m venv "$WORK/venv-$rev"
    "$WORK/venv-$rev/bin/pip" install -q "$src"
  fi
  mkdir -p "$WORK/jobs" "$WORK/sizes" "$WORK/logs"
  [ -d "$JOBS" ] && cp -an "$JOBS/." "$WORK/jobs/"          # the kept jobs (never over newer files)
  [ -d "$SIZES" ] && cp -an "$SIZES/." "$WORK/sizes/"       # and the runs at other sizes
  cd "$src"
  for q in 1 2; do
    cores=$((q - 1))
    [ "$(nproc)" -lt 2 ] && cores=0
    if [ $q = 1 ]; then items=("${QUEUE1[@]}"); else items=("${QUEUE2[@]}"); fi
    # the loop's own name lets pause/stop find it; argv[0] of python names the running job's process
    JAXGRAN_NATIVE_THREADS=1 nohup taskset -c $cores nice -n 10 bash -c '
      py=$1; out=$2; exps=$3; sizes=$4; shift 4
      for item in "$@"; do
        read -r -a args <<< "$item"
        if [ "${args[0]}" = size ]; then          # size NAME CONFIG REVOLUTIONS
          d="$sizes/${args[1]}/s0"
          if [ -f "$d/run.h5" ]; then cmd=(resume "$d" --revolutions "${args[3]}")
          else cmd=(run "$exps/${args[2]}" --out "$d" --revolutions "${args[3]}" --force --set run.snapshot_every=25)
          fi
          cmd+=(--quiet --no-plots)
        else
          cmd=(reproduce --quiet --out "$out" --experiments "$exps" --set run.snapshot_every=10 --set run.checkpoint_every=5 "${args[@]}")
        fi
        "$py" -c "import sys; sys.argv[0] = \"jaxgran-campaign-queue\"; from jaxgran.cli import console; sys.exit(console())" \
          "${cmd[@]}" || exit $?
      done' jaxgran-campaign-loop "$WORK/venv-$rev/bin/python" "$WORK/jobs" "$src/experiments" "$WORK/sizes" "${items[@]}" \
      >> "$WORK/logs/queue$q.log" 2>&1 &
  done
  echo "campaign: two queues started from $rev; logs in $WORK/logs" ;;
pause) for p in $(pids); do kill -STOP "$p"; done ;;
cont) for p in $(pids); do kill -CONT "$p"; done ;;
stop) for p in $(pgrep -f "jaxgran-campaign-loop"); do kill -TERM "$p"; done; for p in $(pids); do kill -TERM "$p"; done ;;
sync)
  "$0" pause
  mkdir -p "$JOBS"
  for pair in "$WORK/jobs:$JOBS" "$WORK/sizes:$SIZES"; do
    from=${pair%%:*}; to=${pair#*:}
    [ -d "$from" ] || continue
    (cd "$from" && find . -type f ! -name '.*.lock' ! -name '*.tmp' ! -name '*.tmp.*' ! -name '*.png' -print0 |
       while IFS= read -r -d '' f; do
         if [ ! -e "$to/$f" ] || ! cmp -s "$f" "$to/$f"; then mkdir -p "$to/$(dirname "$f")"; cp -p "$f" "$to/$f"; fi
       done)
  done
  "$0" cont
  echo "campaign: jobs copied into $JOBS" ;;
status)
  py=$(ls -d "$WORK"/venv-*/bin/python 2>/dev/null | tail -1)
  py=${py:-python3}
  for d in "$WORK"/jobs/*/s* "$JOBS"/*/s* "$WORK"/sizes/*/s* "$SIZES"/*/s*; do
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

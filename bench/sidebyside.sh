#!/usr/bin/env bash
# Speed side by side with the PyBullet originals, in one interleaved run (ours, original, ours,
# original, ...): the originals' own harness, with their two virtual environments made first
# where they are missing (pybullet and the originals' pins, from the package registry).
#
#   make sidebyside ORIGINALS=../shared/originals [SBS_OUT=runs/sidebyside] [ROUNDS=3]
#   bash bench/sidebyside.sh ORIGINALS OUT      # the same
#
# ORIGINALS: the folder that holds sidebyside.sh, summarize_sidebyside.py, language-table/ and
# cliport/ (the originals' README says what they are). OUT gets one JSON and log per round and
# suite, uptime.log (the load before every run) and summary.md (per-round medians, process CPU
# and wall, and the ratio original / ours). The ratios are the only speed claims the README
# makes; a run on a loaded machine says so in uptime.log. Refuses an OUT that holds results.
set -euo pipefail
ORIGINALS="${1:?usage: bench/sidebyside.sh ORIGINALS OUT}"
OUT="${2:?usage: bench/sidebyside.sh ORIGINALS OUT}"
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
ORIGINALS="$(cd "$ORIGINALS" && pwd)"
for f in sidebyside.sh summarize_sidebyside.py language-table cliport; do
  [ -e "$ORIGINALS/$f" ] || { echo "error: $ORIGINALS has no $f: ORIGINALS must be the originals' folder (sidebyside.sh, summarize_sidebyside.py, language-table/, cliport/)" >&2; exit 2; }
done
if compgen -G "$OUT/*_r*.json" > /dev/null; then
  echo "error: $OUT already holds results of a run; choose another SBS_OUT (or remove it)" >&2
  exit 2
fi
mkdir -p "$OUT"
OUT="$(cd "$OUT" && pwd)"
VENVS="${SBS_VENVS:-$ROOT/runs/sidebyside-venvs}"

venv() {  # venv NAME PACKAGES...: a virtual environment with the originals' dependencies
  local dir="$VENVS/$1"; shift
  if [ ! -x "$dir/bin/python" ] || [ ! -f "$dir/.done" ]; then
    echo "making $dir (once)" >&2
    python3 -m venv "$dir" >&2
    "$dir/bin/pip" install -q "$@" >&2
    touch "$dir/.done"
  fi
  echo "$dir/bin/python"
}
LT_PY="$(venv ltvenv pybullet 'gym<=0.23' 'numpy<2' scipy opencv-python-headless absl-py six imageio)"
CP_PY="$(venv cpvenv pybullet 'numpy<2' transforms3d scipy opencv-python-headless pillow pyyaml six imageio 'gym<=0.23')"

OURS_SRC="$ROOT" LT_SRC="$ORIGINALS/language-table" LT_PY="$LT_PY" CP_SRC="$ORIGINALS/cliport" \
  CP_PY="$CP_PY" OUT="$OUT" ROUNDS="${ROUNDS:-3}" bash "$ORIGINALS/sidebyside.sh"
{
  echo "# Side by side with the originals, $(date -u +%Y-%m-%dT%H:%MZ), $(nproc) cores, $(uname -m)"
  python3 "$ORIGINALS/summarize_sidebyside.py" "$OUT"
} > "$OUT/summary.md"
cat "$OUT/summary.md"
echo "wrote $OUT/summary.md"

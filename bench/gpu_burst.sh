#!/usr/bin/env bash
# One call on a bare GPU machine (e.g. the device tool's H100): paper-scale SlotDiT training
# from the committed compact latents cache, for a wall budget, then the plans scored and the
# EMA weights written to $OUT in float16 shards of at most 16 MiB with manifest.json.
#
#   OUT=/path/to/out bash bench/gpu_burst.sh          # on the GPU machine, from the repo root
#   python -m agents import-burst OUT --out CKPT       # back home: a SlotDiT checkpoint
#
# Settings (environment): CACHE, IDM, SIZES ("384x8": the largest whose weights come back), BUDGET_MIN (8), BATCH (256),
# DEVICE (auto), EXTRA (more `burst` flags). torch must be installed on the machine (a CUDA
# wheel is gigabytes: it cannot travel with the checkout); the sandbox's other dependencies
# are installed from wheels/ when the checkout carries them and they are missing.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${OUT:?set OUT to the output folder, e.g. the device tool OUT}"
CACHE="${CACHE:-assets/latents/lt_block4_wide}"
IDM="${IDM:-assets/checkpoints/idm_lt_block4_compact}"
SIZES="${SIZES:-384x8}"
BUDGET_MIN="${BUDGET_MIN:-8}"
BATCH="${BATCH:-256}"
DEVICE="${DEVICE:-auto}"
PY="${PYTHON:-python3}"
started=$(date +%s)

if ! "$PY" -c "import torch" 2>/dev/null; then
    echo "gpu_burst: torch is not installed for $PY; install it on the machine first" >&2
    exit 2
fi
if ! "$PY" -c "import agents.cli, sandbox" 2>/dev/null; then
    if [ -d wheels ]; then
        "$PY" -m pip install --quiet --no-index --find-links wheels -e . \
            || { echo "gpu_burst: the wheels in wheels/ do not cover what is missing" >&2; exit 2; }
    else
        "$PY" -m pip install --quiet --no-deps -e . >/dev/null 2>&1 || true
        "$PY" -c "import agents.cli, sandbox" || {
            echo "gpu_burst: the sandbox's dependencies are missing and no wheels/ came with" \
                 "the checkout" >&2; exit 2; }
    fi
fi
"$PY" -c "import torch; print('gpu_burst: torch', torch.__version__, 'cuda',
torch.cuda.is_available(), torch.cuda.get_device_name(0) if torch.cuda.is_available() else '')"

# shellcheck disable=SC2086  # SIZES and EXTRA are word lists
MUJOCO_GL="${MUJOCO_GL:-egl}" "$PY" -m agents burst --cache "$CACHE" --idm "$IDM" \
    --out "$OUT" --sizes $SIZES --budget-min "$BUDGET_MIN" --batch-size "$BATCH" \
    --device "$DEVICE" ${EXTRA:-}
echo "gpu_burst: done in $(( $(date +%s) - started )) s; $(ls "$OUT" | wc -l) files in $OUT"

#!/usr/bin/env bash
# Copy a finished sweep into results/<sweep folder name>/ and evaluate every run greedily on fresh episodes.
#   results/export_sweep.sh SWEEP_DIR EVAL_SEED [EPISODES]
# Per run (SETTING/sN/): what results/export.sh writes for one run, without its plot — config.json
#   progress.csv episodes.csv policy.npz best_policy.npz eval.json eval_best.json (with policy_sha256) —
#   and, when `tinyrl sweep-eval` found one, the first kept snapshot that passed, snapshots/policy-STEP.npz,
#   with snapshots/first_passing.json (its step, its policy_sha256, its 100-episode mean and std).
# For the sweep: sweep.json summary.md summary.json curve.png, and baseline.json / snapshot_eval.json
#   when they exist. Run `tinyrl plot SWEEP_DIR` (and sweep-eval) first: the summary is copied, not made.
set -euo pipefail
sweep=${1%/} seed=$2 episodes=${3:-100}
here=$(dirname "$0")
out=$here/$(basename "$sweep")
mkdir -p "$out"
python=${PYTHON:-$(dirname "$(command -v "${TINYRL:-tinyrl}")")/python}
for run in "$sweep"/*/s*/; do
    run=${run%/}
    rel=${run#"$sweep"/}
    if ! "$python" -c "import sys; from pathlib import Path; from tinyrl.sweep import is_done; sys.exit(not is_done(Path(sys.argv[1])))" "$run"; then
        echo "export_sweep: $rel is not finished; skipped (export again when it is)" >&2
        continue
    fi
    OUT="$out/$rel" PLOT=0 "$here/export.sh" "$run" "$seed" "$episodes"
done
cp "$sweep"/{sweep.json,summary.md,summary.json,curve.png} "$out"/
for f in baseline.json snapshot_eval.json; do
    if [ -f "$sweep/$f" ]; then cp "$sweep/$f" "$out"/; fi
done
if [ -f "$sweep/snapshot_eval.json" ]; then          # the first passing snapshot of each run, and its hash
    "$python" - "$sweep" "$out" <<'PY'
import json, shutil, sys
from pathlib import Path
from tinyrl.policy import policy_sha256
sweep, out = Path(sys.argv[1]), Path(sys.argv[2])
for name, run in json.loads((sweep / "snapshot_eval.json").read_text())["runs"].items():
    if run["first_step"] is not None and (out / name).is_dir():   # snapshots/policy-STEP.npz, zero-padded
        snap, = (p for p in (sweep / name / "snapshots").glob("policy-*.npz")
                 if int(p.stem.split("-")[1]) == run["first_step"])
        (out / name / "snapshots").mkdir(exist_ok=True)
        shutil.copy2(snap, out / name / "snapshots" / snap.name)
        record = {"step": run["first_step"], "policy": f"snapshots/{snap.name}",
                  "policy_sha256": policy_sha256(snap), **run["evaluated"][-1]}
        (out / name / "snapshots" / "first_passing.json").write_text(json.dumps(record, indent=2) + "\n")
PY
fi

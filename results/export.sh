#!/usr/bin/env bash
# Copy a finished run into results/<algo>-<env>/ and evaluate it greedily on fresh episodes.
#   results/export.sh RUN_DIR EVAL_SEED [EPISODES]
# Writes: config.json progress.csv episodes.csv policy.npz (final) best_policy.npz curve.png (success.png
#         for goal tasks)
#         eval.json (policy.npz) eval_best.json (best_policy.npz): episode i is reset with EVAL_SEED + i.
# Each eval*.json also records "policy_sha256", the hash of the policy file it evaluated
# (tinyrl.policy.policy_sha256), so tests/test_results.py can tell that policy from any other.
# TINYRL: the tinyrl command (default: tinyrl on PATH); PYTHON: a Python that imports tinyrl (default:
# the python beside that command, i.e. the same virtualenv); OUT: the folder to write (default
# results/<algo>-<env>; the run's own folder: evaluate it in place); PLOT=0: no curve.png / success.png (a sweep's runs share the sweep's plot).
set -euo pipefail
run=$1 seed=$2 episodes=${3:-100}
tinyrl=${TINYRL:-tinyrl}
python=${PYTHON:-$(dirname "$(command -v "$tinyrl")")/python}
# results/<algo>-<env id>, and -pixels for a run from pixels (config.json's run.env: a spec, or a bare id before specs)
algo=$(python3 -c "import json,sys; c=json.load(open(sys.argv[1])); e=c['run']['env']; e=e if isinstance(e, dict) else {'id': e}; print(c['run']['algo'] + '-' + e['id'] + ('-pixels' if e.get('pixels') else ''))" "$run/config.json")
out=${OUT:-$(dirname "$0")/$algo}
mkdir -p "$out"

# record_hash EVAL_JSON POLICY_NPZ: put "policy_sha256" right after "policy" in the evaluation record
record_hash() {
    "$python" - "$1" "$2" <<'PY'
import json, sys
from pathlib import Path
from tinyrl.policy import policy_sha256
record_path, policy = Path(sys.argv[1]), sys.argv[2]
record = {}
for key, value in json.loads(record_path.read_text()).items():
    record[key] = value
    if key == "policy":
        record["policy_sha256"] = policy_sha256(policy)
record_path.write_text(json.dumps(record, indent=2) + "\n")
PY
}

if [ "$(cd "$run" && pwd -P)" != "$(cd "$out" && pwd -P)" ]; then     # OUT may be the run's own folder
    cp "$run"/{config.json,progress.csv,episodes.csv,policy.npz,best_policy.npz} "$out"/
fi
if [ "${PLOT:-1}" != 0 ]; then
    seed_of_run=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['run']['seed'])" "$run/config.json")
    title="$algo, seed $seed_of_run"
    "$tinyrl" plot "$run" --out "$out/curve.png" --title "$title"
    if head -1 "$run/progress.csv" | grep -q eval_success; then     # a goal task: the success-rate curve too
        "$tinyrl" plot "$run" --metric eval_success --out "$out/success.png" --title "$title"
    fi
fi
"$tinyrl" eval "$out" --episodes "$episodes" --seed "$seed" --out "$out/eval.json"
record_hash "$out/eval.json" "$out/policy.npz"
"$tinyrl" eval "$out/best_policy.npz" --episodes "$episodes" --seed "$seed" --out "$out/eval_best.json"
record_hash "$out/eval_best.json" "$out/best_policy.npz"

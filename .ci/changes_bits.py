"""Does a numeric path change any bit? CI's second pass re-runs the numerically sensitive tests under
other settings; that proves something only if those settings change what the tests compute.

    python .ci/changes_bits.py VAR=VALUE [VAR=VALUE ...]      # exit 0 if some bit changed, else 1
    python .ci/changes_bits.py --compute                        # (internal) print the digests

Computes, once with the default path (one BLAS thread, NumPy's own SIMD dispatch) and once with the
given variables, each in a fresh process:
- a committed re-run: the per-step rewards of the first greedy episode of results/td3-Pendulum-v1 and
  of the first 300 steps of results/td3-BipedalWalker-v3, as the result tests re-run them;
- training: 400 steps of TD3 on Pendulum with 256-256 networks and batch 256 (300 gradient steps),
  as the learning tests train: the actor's weights at the end.
It prints, for each, whether the bits differ. It refuses OPENBLAS_CORETYPE: forcing another CPU's kernel
is not a path CI may take (it can pick instructions the CPU lacks).
"""

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
DEFAULT = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}


def digest(array) -> str:
    import numpy as np
    return hashlib.sha256(np.ascontiguousarray(array).tobytes()).hexdigest()[:16]


def compute() -> dict:
    import tempfile

    import numpy as np

    from tinyrl.envs import make_env
    from tinyrl.machine import describe, fingerprint
    from tinyrl.policy import load_policy
    from tinyrl.train import new_run, train

    out = {"machine": describe(fingerprint())}
    for name, env_id, steps in (("re-run td3-Pendulum-v1", "Pendulum-v1", 200),
                                ("re-run td3-BipedalWalker-v3", "BipedalWalker-v3", 300)):
        policy, env = load_policy(REPO / "results" / name.split()[1]), make_env(env_id)
        obs, _ = env.reset(seed=100)
        rewards = []
        for _ in range(steps):
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            rewards.append(reward)
            if terminated or truncated:
                break
        out[name] = digest(np.array(rewards))
    with tempfile.TemporaryDirectory() as tmp:
        run = new_run("td3", "Pendulum-v1", Path(tmp) / "run", seed=0,
                      agent_overrides={"hidden": [256, 256], "batch_size": 256, "start_steps": 100},
                      run_overrides={"steps": 400, "eval_every": 400, "eval_episodes": 1})
        train(run, progress=False)
        arrays = np.load(run / "policy.npz")
        out["training td3-Pendulum-v1"] = digest(np.concatenate([arrays[k].ravel() for k in sorted(arrays.files)
                                                                 if k.startswith("actor/")]))
    return out


def run_child(extra: dict) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("NPY_DISABLE_CPU_FEATURES", "OPENBLAS_NUM_THREADS",
                                                            "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    env.update(DEFAULT)
    env.update(extra)
    done = subprocess.run([sys.executable, __file__, "--compute"], env=env, capture_output=True, text=True,
                          cwd=REPO, timeout=600)
    if done.returncode != 0:
        sys.exit(f"changes_bits: the computation failed under {extra or 'the default path'}:\n{done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv) -> int:
    if argv == ["--compute"]:
        print(json.dumps(compute()))
        return 0
    if not argv or any("=" not in arg for arg in argv):
        sys.exit("changes_bits: give the settings as VAR=VALUE, e.g. OPENBLAS_NUM_THREADS=2")
    extra = dict(arg.split("=", 1) for arg in argv)
    if "OPENBLAS_CORETYPE" in extra:
        sys.exit("changes_bits: OPENBLAS_CORETYPE is not a numeric path CI may use")
    base, other = run_child({}), run_child(extra)
    print(f"default path: {base.pop('machine')}\nwith {' '.join(argv)}: {other.pop('machine')}")
    changed = [name for name in base if base[name] != other[name]]
    for name in base:
        print(f"  {name}: {'bits changed' if name in changed else 'the same bits'}")
    if not changed:
        print(f"changes_bits: {' '.join(argv)} changes no bit of what the tests compute: "
              "a pass under it proves nothing")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""tinyrl bench: the command runs in seconds at tiny sizes and reports every field; the wall-clock estimate
is the arithmetic it claims; the kernel suggestion (a pure function) names another kernel only when it
was clearly faster, fed fabricated measurements; and no test here sets OPENBLAS_CORETYPE in its own
process: the kernel comparison's child processes are faked, never started."""

import json
import math
import os
import re
from pathlib import Path

import pytest
from conftest import INHERITED_CORETYPE

from tinyrl import kernels
from tinyrl.bench import duration, estimate, kernel_advice
from tinyrl.cli import main
from tinyrl.kernels import candidate_kernels, compare_kernels, suggest_kernel

TINY_SET = ["--set", "hidden=[8,8]", "--set", "batch_size=16"]
XEON_FLAGS = set("fpu sse4_2 avx avx2 fma avx512f avx512bw avx512dq avx512vl avx512cd avx512_bf16 "
                 "avx512_fp16 amx_tile".split())
EPYC_FLAGS = set("fpu sse4_2 avx avx2 fma".split())


def _bench_json(capsys, *extra):
    capsys.readouterr()
    assert main(["bench", "td3", "--env", "Pendulum-v1", "--quick", "--json", *TINY_SET, *extra]) == 0
    return json.loads(capsys.readouterr().out)


def test_quick_bench_reports_every_field_in_seconds(capsys):
    r = _bench_json(capsys)
    assert r["update_ms"] > 0 and len(r["update_ms_all"]) == 3 and r["update_cycle"] == 2     # TD3: d = 2
    assert r["sizes"] == {"hidden": [8, 8], "batch_size": 16, "obs_dim": 3, "act_dim": 1}
    assert all(r["rates"][k] > 0 for k in ("warmup", "train", "greedy"))
    assert r["blas"]["blas_threads"] in (1, None) and "blas_kernel" in r["blas"]
    assert r["run"]["steps"] == 20_000 and r["run"]["start_steps"] == 1_000     # the Pendulum preset's
    assert r["run"]["eval_steps_max"] == math.ceil(20_000 / 2_000) * 10 * 200   # 10 evaluations × 10 × 200
    assert "kernels" not in r                                                   # --quick skips them
    assert os.environ.get("OPENBLAS_CORETYPE") == INHERITED_CORETYPE           # the bench left it as it was


def test_reported_estimate_is_the_rates_arithmetic(capsys):
    r = _bench_json(capsys)
    run, rates, est = r["run"], r["rates"], r["estimate"]
    assert est["warmup_s"] == pytest.approx(run["start_steps"] / rates["warmup"])
    assert est["train_s"] == pytest.approx((run["steps"] - run["start_steps"]) / rates["train"])
    assert est["eval_max_s"] == pytest.approx(run["eval_steps_max"] / rates["greedy"])
    assert est["total_s"] == pytest.approx(est["warmup_s"] + est["train_s"])


def test_text_report_names_update_rate_blas_and_estimate(capsys):
    capsys.readouterr()
    assert main(["bench", "td3", "--env", "Pendulum-v1", "--quick", *TINY_SET]) == 0
    out = capsys.readouterr().out
    for needle in ("one gradient step:", "env steps/s:", "a run of 20,000 steps", "BLAS thread", "warm-up 1,000"):
        assert needle in out, out


def test_estimate_arithmetic():
    e = estimate(1_000_000, 10_000, warmup_rate=5_000, train_rate=100, eval_steps_max=800_000, greedy_rate=4_000)
    assert (e["warmup_s"], e["train_s"], e["eval_max_s"]) == (2.0, 9_900.0, 200.0)
    assert (e["total_s"], e["total_max_s"]) == (9_902.0, 10_102.0)
    short = estimate(500, 1_000, warmup_rate=100, train_rate=10)               # the run ends inside the warm-up
    assert (short["warmup_s"], short["train_s"], short["eval_max_s"]) == (5.0, 0.0, 0.0)
    assert [duration(s) for s in (7_502, 450, 42, 2.54)] == ["2 h 05 min", "7 min 30 s", "42 s", "2.5 s"]


def test_kernel_suggested_in_the_known_epyc_case():
    """OpenBLAS's Haswell kernel on an AMD EPYC (AVX2): 46 ms per TD3 update; Sandybridge: 24 ms."""
    s = suggest_kernel("Haswell", {"Haswell": [46.0, 47.5, 45.2], "Sandybridge": [24.1, 25.0, 23.8],
                                   "Zen": [45.0, 46.9, 46.1]})
    assert s["kernel"] == "Sandybridge" and s["speedup"] == pytest.approx(46.0 / 24.1)
    advice = kernel_advice(s, "td3", "BipedalWalker-v3")
    assert "OPENBLAS_CORETYPE=Sandybridge tinyrl train td3 --env BipedalWalker-v3" in advice
    assert "never in tests or CI" in advice and "resume it with the same variable" in advice


@pytest.mark.parametrize("rounds, why", [
    ({"SkylakeX": [6.1, 7.2, 6.8], "Haswell": [7.5, 7.5, 8.0], "Sandybridge": [10.0, 10.4, 10.7]}, "the fastest"),
    ({"SkylakeX": [10.0, 10.1, 9.9], "Haswell": [9.5, 9.4, 9.6]}, "less than 10% faster"),
    ({"SkylakeX": [10.0, 10.0, 10.0], "Haswell": [7.0, 7.0, 11.0]}, "not faster in every round"),
])
def test_no_kernel_suggested_unless_clearly_faster(rounds, why):
    s = suggest_kernel("SkylakeX", rounds)
    assert s["kernel"] is None and why in s["reason"], s
    assert kernel_advice(s, "td3", "Pendulum-v1").startswith("kernel: ")
    assert "OPENBLAS_CORETYPE" not in kernel_advice(s, "td3", "Pendulum-v1")


def test_candidate_kernels_follow_the_cpu_flags():
    assert candidate_kernels("GenuineIntel", XEON_FLAGS) == ["Sandybridge", "Haswell", "SkylakeX", "Cooperlake",
                                                            "SapphireRapids"]
    assert candidate_kernels("AuthenticAMD", EPYC_FLAGS) == ["Sandybridge", "Haswell", "Zen"]
    assert candidate_kernels("GenuineIntel", EPYC_FLAGS) == ["Sandybridge", "Haswell"]   # Zen: AMD only
    assert candidate_kernels("", set()) == []                                          # arm64, macOS


def test_compare_kernels_takes_turns_and_measures_each_loaded_kernel_once(monkeypatch):
    """Child processes faked: Zen loads Haswell here, so it is measured once, as Haswell."""
    loads = {None: "Haswell", "Sandybridge": "Sandybridge", "Haswell": "Haswell", "Zen": "Haswell"}
    ms = {None: 46.0, "Sandybridge": 24.0, "Haswell": 46.0}
    calls = []

    def fake_child(kernel, job, timeout=600):
        if job.get("probe"):
            return {"kernel": loads[kernel]}
        calls.append(kernel)
        return {"kernel": loads[kernel], "update_ms": [ms[kernel]] * job["repeats"]}

    monkeypatch.setattr(kernels, "run_child", fake_child)
    c = compare_kernels("td3", "BipedalWalker-v3", {}, ["Sandybridge", "Haswell", "Zen"], rounds=3, repeats=4)
    assert c["default"] == "Haswell" and c["loads"]["Zen"] == "Haswell"
    assert c["rounds"] == {"Haswell": [46.0] * 3, "Sandybridge": [24.0] * 3}
    assert calls == [None, "Sandybridge", "Sandybridge", None, None, "Sandybridge"]      # each round one further on
    assert c["suggestion"]["kernel"] == "Sandybridge"


def test_child_environment_sets_the_kernel_only_for_the_child():
    env = kernels._child_env("Sandybridge")
    assert env["OPENBLAS_CORETYPE"] == "Sandybridge" and env["OPENBLAS_NUM_THREADS"] == "1"
    # None: the child inherits this process's environment as it is (a kernel the machine set stays set)
    assert kernels._child_env(None).get("OPENBLAS_CORETYPE") == INHERITED_CORETYPE
    assert os.environ.get("OPENBLAS_CORETYPE") == INHERITED_CORETYPE


def test_default_child_inherits_a_kernel_the_machine_set(monkeypatch):
    """Some machines set OPENBLAS_CORETYPE for every process: the default child keeps it, as every tinyrl
    run started there does; asking for a kernel replaces it. (A stand-in dict, not the real environment.)"""
    stand_in = {"PATH": os.environ.get("PATH", ""), "OPENBLAS_CORETYPE": "Haswell"}
    monkeypatch.setattr(os, "environ", stand_in)
    assert kernels._child_env(None)["OPENBLAS_CORETYPE"] == "Haswell"
    assert kernels._child_env("Sandybridge")["OPENBLAS_CORETYPE"] == "Sandybridge"
    stand_in.pop("OPENBLAS_CORETYPE")
    assert "OPENBLAS_CORETYPE" not in kernels._child_env(None)


def test_no_test_sets_openblas_coretype_in_its_own_process():
    """A kernel forced in a test process could run instructions the CPU lacks, and changes every bit."""
    setting = re.compile(r"""(environ\s*\[\s*["']OPENBLAS_CORETYPE|setenv\(\s*["']OPENBLAS_CORETYPE|"""
                         r"""environ\.(setdefault|update)\([^)]*OPENBLAS_CORETYPE)""")
    for path in Path(__file__).parent.glob("*.py"):
        assert not setting.search(path.read_text()), f"{path.name} sets OPENBLAS_CORETYPE"


@pytest.mark.parametrize("argv, needle", [
    (["--kernels", "Bogus"], "not a kernel tinyrl knows"),
    (["--repeats", "0"], "--repeats 0: it must be an integer in [1, 10000]"),
    (["--rounds", "101"], "--rounds 101"),
])
def test_bad_bench_arguments_are_one_line(capsys, argv, needle):
    capsys.readouterr()
    assert main(["bench", "td3", "--env", "Pendulum-v1", *TINY_SET, *argv]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_goal_task_bench_waits_for_whole_episodes(capsys):
    """HER samples only from complete episodes: the warm-up holds a minibatch and an episode more."""
    pytest.importorskip("gymnasium_robotics")
    capsys.readouterr()
    assert main(["bench", "td3", "--env", "FetchReach-v4", "--quick", "--json", *TINY_SET]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["bursts"]["warmup"] >= 16 + 50 and r["update_ms"] > 0 and r["run"]["episode_limit"] == 50


def test_the_child_process_answers_without_the_variable():
    """The real child protocol (python -m tinyrl.kernels), started with no kernel asked for: it loads
    the kernel this process has, and a measuring job returns its update times."""
    from tinyrl.machine import blas_info

    assert kernels.run_child(None, {"probe": True}) == {"kernel": blas_info()["blas_kernel"]}
    job = {"algo": "td3", "env": "Pendulum-v1", "set": {"hidden": [8, 8], "batch_size": 16}, "repeats": 2,
           "warmup": 50}
    answer = kernels.run_child(None, job)
    assert len(answer["update_ms"]) == 2 and all(t > 0 for t in answer["update_ms"])

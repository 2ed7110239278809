"""plot, record and eval lose nothing and never show a traceback: an output is replaced atomically (a full
disk leaves the old PNG / GIF / JSON whole and no temporary file), a failed write names its file and
cause, record holds only the frames it keeps (scaled, uint8), and every out-of-range value is one line
(exit code 2) naming the value and its range, checked before anything large is allocated."""

import errno
import tracemalloc

import numpy as np
import pytest
from conftest import TINY, finished_tiny_run

from tinyrl.checkpoint import load_npz, save_npz
from tinyrl.cli import main
from tinyrl.train import new_run

ENOSPC = OSError(errno.ENOSPC, "No space left on device")
OLD = b"the old file, whole"


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A tiny finished Pendulum run, a policy whose metadata names env 5, and a progress.csv with a bad cell."""
    root = tmp_path_factory.mktemp("world")
    run = finished_tiny_run(root / "run")
    arrays, meta = load_npz(run / "policy.npz")
    save_npz(root / "env5.npz", arrays, dict(meta, env=5))
    for name, std in (("bad_std", "abc"), ("huge_step", None)):
        folder = root / name
        folder.mkdir()
        rows = ["step,eval_mean,eval_std", "100,-5,1", "200,-4,1", "300,-3,1", "400,-2,1"]
        rows[2] = f"200,-4,{std}" if std else f"1{'0' * 30},-4,1"
        (folder / "progress.csv").write_text("\n".join(rows) + "\n")
    return root


def _one_line_error(capsys, argv) -> str:
    """Run the command; -> its one error line (exit code 2, no traceback)."""
    capsys.readouterr()
    try:
        code = main([str(a) for a in argv])
    except SystemExit as e:                                # argparse's own errors
        code = e.code
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("tinyrl: error:") and "Traceback" not in err, err
    return lines[0]


def _fail_after_some_bytes(target, *args, **kwargs):
    """A writer on a full disk: some bytes reach the file, then ENOSPC."""
    if hasattr(target, "write"):
        target.write(b"half a file")
    else:
        with open(target, "wb") as f:
            f.write(b"half a file")
    raise ENOSPC


# ---- 1, 5. a full disk leaves the old output whole, no temporary, and the message names the file ----------
def test_plot_on_a_full_disk_keeps_the_old_png_and_names_it(world, tmp_path, capsys, monkeypatch):
    from matplotlib.figure import Figure

    out = tmp_path / "curve.png"
    out.write_bytes(OLD)
    monkeypatch.setattr(Figure, "savefig", lambda self, fname, *a, **k: _fail_after_some_bytes(fname))
    line = _one_line_error(capsys, ["plot", world / "run", "--out", out])
    assert str(out) in line and "no space left on device" in line.lower(), line
    assert out.read_bytes() == OLD and sorted(p.name for p in tmp_path.iterdir()) == ["curve.png"]


@pytest.mark.parametrize("name", ["walk.gif", "walk.png"])
def test_record_on_a_full_disk_keeps_the_old_file_and_names_it(world, tmp_path, capsys, monkeypatch, name):
    from PIL import Image

    out = tmp_path / name
    out.write_bytes(OLD)
    monkeypatch.setattr(Image.Image, "save", lambda self, fp, *a, **k: _fail_after_some_bytes(fp))
    line = _one_line_error(capsys, ["record", world / "run", "--out", out, "--max-steps", "3", "--scale", "0.1"])
    assert str(out) in line and "no space left on device" in line.lower(), line
    assert out.read_bytes() == OLD and sorted(p.name for p in tmp_path.iterdir()) == [name]


def test_eval_json_on_a_full_disk_names_the_file(world, tmp_path, capsys, monkeypatch):
    import tinyrl.checkpoint

    out = tmp_path / "eval.json"
    out.write_bytes(OLD)

    def full(fd):
        raise ENOSPC
    monkeypatch.setattr(tinyrl.checkpoint.os, "fsync", full)
    line = _one_line_error(capsys, ["eval", world / "run", "--episodes", "1", "--out", out])
    assert str(out) in line and "no space left on device" in line.lower(), line
    assert out.read_bytes() == OLD and sorted(p.name for p in tmp_path.iterdir()) == ["eval.json"]


def test_a_run_file_on_a_full_disk_is_named(tmp_path, capsys, monkeypatch):
    import tinyrl.checkpoint

    run = new_run("td3", "Pendulum-v1", tmp_path / "r", agent_overrides=TINY,
                  run_overrides={"steps": 200, "eval_every": 200, "eval_episodes": 1, "checkpoint_every": 100})

    def full(fd):
        raise ENOSPC
    monkeypatch.setattr(tinyrl.checkpoint.os, "fsync", full)
    line = _one_line_error(capsys, ["train", "--resume", run, "--no-progress"])
    assert f"{run}/" in line and "no space left on device" in line.lower(), line
    assert not list(run.glob("*.tmp"))



def test_a_log_row_on_a_full_disk_names_its_csv(tmp_path, capsys, monkeypatch):
    import csv

    run = new_run("td3", "Pendulum-v1", tmp_path / "r", agent_overrides=TINY,
                  run_overrides={"steps": 200, "eval_every": 200, "eval_episodes": 1, "log_every": 100})
    header = csv.DictWriter.writerow

    def full(self, row):
        if isinstance(row.get("step"), int):                   # a row, not the header
            raise ENOSPC
        return header(self, row)
    monkeypatch.setattr(csv.DictWriter, "writerow", full)
    line = _one_line_error(capsys, ["train", "--resume", run, "--no-progress"])
    assert (f"{run}/progress.csv" in line or f"{run}/episodes.csv" in line) and "no space left" in line.lower(), line

# ---- 2. record holds only the frames it keeps, already scaled, as uint8 ----------------------------------
def test_record_keeps_only_every_kth_frame_scaled_as_uint8(world, tmp_path, monkeypatch):
    import tinyrl.record

    written = []
    monkeypatch.setattr(tinyrl.record, "_write", lambda frames, *a: written.append(list(frames)))
    tinyrl.record.record(world / "run", tmp_path / "p.gif", episodes=2, max_steps=20, every=4, scale=0.1)
    frames = written[0]
    assert len(frames) == 11                               # 2 × 21 frames in a row, every 4th: 0, 4, …, 40
    assert all(f.dtype == np.uint8 and f.shape == (50, 50, 3) for f in frames), [(f.dtype, f.shape) for f in frames]


def test_record_peak_memory_is_a_few_raw_frames_not_all_of_them(world, tmp_path):
    """Pendulum renders 500 × 500 × 3 = 750 kB frames; 61 of them were all held until the end (46 MB)."""
    from tinyrl.record import record

    record(world / "run", tmp_path / "warm.gif", max_steps=2, scale=0.1)       # imports, pygame, fonts
    tracemalloc.start()
    try:
        record(world / "run", tmp_path / "p.gif", max_steps=60, every=10, scale=0.1)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    raw = 500 * 500 * 3
    assert peak < 8 * raw, f"peak {peak / 1e6:.1f} MB traced, {peak / raw:.1f} raw frames"


def test_record_stops_with_a_message_when_its_frames_outgrow_the_budget(world, tmp_path, capsys, monkeypatch):
    import tinyrl.record

    monkeypatch.setattr(tinyrl.record, "MAX_FRAME_BYTES", 10 * 50 * 50 * 3)       # ten frames at --scale 0.1
    line = _one_line_error(capsys, ["record", world / "run", "--out", tmp_path / "p.gif", "--scale", "0.1"])
    assert "--every" in line and "--scale" in line and "--max-steps" in line, line
    assert not list(tmp_path.iterdir())


# ---- 3, 4. out-of-range values: one line naming the value and the range, before allocating anything ------
@pytest.mark.parametrize("args, says", [
    (["--fps", "1e-9"], ["--fps 1e-09", "[0.01, 1000]"]),
    (["--fps", "nan"], ["--fps nan", "[0.01, 1000]"]),
    (["--scale", "inf"], ["--scale inf", "(0, 4]"]),
    (["--scale", "1000"], ["--scale 1000", "(0, 4]"]),
    (["--every", str(10**20)], [f"--every {10**20}", "[1, 1000]"]),
    (["--every", "0"], ["--every 0", "[1, 1000]"]),
    (["--episodes", str(10**23)], [f"--episodes {10**23}", "[1, 1000000]"]),
], ids=lambda v: " ".join(v) if isinstance(v, list) and v[0].startswith("--") else None)
def test_record_out_of_range_is_one_line_before_rendering(world, tmp_path, capsys, monkeypatch, args, says):
    from PIL import Image

    def never(*a, **k):                          # what --scale 1000 did: resize to 500,000² pixels
        raise MemoryError
    monkeypatch.setattr(Image.Image, "resize", never)
    line = _one_line_error(capsys, ["record", world / "run", "--out", tmp_path / "p.gif", "--max-steps", "2", *args])
    assert all(s in line for s in says) and "buffer_size" not in line, line
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("episodes", [10**12, 10**23])
def test_eval_too_many_episodes_is_one_line_naming_the_range(world, capsys, episodes):
    line = _one_line_error(capsys, ["eval", world / "run", "--episodes", episodes])
    assert f"--episodes {episodes}" in line and "[1, 1000000]" in line and "buffer_size" not in line, line


def test_out_of_memory_advice_fits_the_command(world, tmp_path, capsys, monkeypatch):
    import tinyrl.evaluate

    def no_memory(*a, **k):
        raise MemoryError
    monkeypatch.setattr(tinyrl.evaluate, "evaluate", no_memory)
    monkeypatch.setattr("tinyrl.train.loop.evaluate", no_memory)
    line = _one_line_error(capsys, ["eval", world / "run", "--episodes", "5"])
    assert "out of memory" in line and "--episodes" in line and "buffer_size" not in line, line


@pytest.mark.parametrize("command", [["eval", "--episodes", "1"], ["record", "--out", "{tmp}/p.gif"]])
def test_a_policy_whose_env_is_a_number_is_one_line(world, tmp_path, capsys, command):
    argv = [command[0], world / "env5.npz", *[a.format(tmp=tmp_path) for a in command[1:]]]
    line = _one_line_error(capsys, argv)
    assert "env5.npz" in line and "env 5" in line and "gymnasium id" in line, line


def test_loading_a_policy_whose_env_is_a_number_is_a_tinyrl_error(world):
    from tinyrl import load_policy
    from tinyrl.errors import TinyRLError

    with pytest.raises(TinyRLError, match="env 5"):
        load_policy(world / "env5.npz")


@pytest.mark.parametrize("folder, says", [("bad_std", ["eval_std", "'abc'", "line 3"]),
                                          ("huge_step", ["step", "1" + "0" * 30, "line 3"])])
def test_plot_names_an_unparsable_cell(world, tmp_path, capsys, folder, says):
    line = _one_line_error(capsys, ["plot", world / folder, "--out", tmp_path / "c.png"])
    assert all(s in line for s in says), line
    assert not list(tmp_path.iterdir())


def test_plot_band_skips_a_non_finite_std_without_misaligning(tmp_path, capsys):
    (tmp_path / "progress.csv").write_text("step,eval_mean,eval_std\n100,-5,1\n200,-4,inf\n300,-3,1\n")
    assert main(["plot", str(tmp_path), "--out", str(tmp_path / "c.png")]) == 0


def test_help_says_the_ranges_the_code_checks(capsys):
    from tinyrl.evaluate import MAX_EPISODES
    from tinyrl.record import FPS_RANGE, MAX_EVERY, MAX_SCALE

    episodes = f"[1, {MAX_EPISODES}]"
    for command, ranges in ((["record"], [f"[{FPS_RANGE[0]:g}, {FPS_RANGE[1]:g}]", f"(0, {MAX_SCALE:g}]",
                                          f"[1, {MAX_EVERY}]", episodes]),
                            (["eval"], [episodes]), (["baseline"], [episodes]), (["sweep-eval"], [episodes])):
        with pytest.raises(SystemExit):
            main([*command, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert all(r in text for r in ranges), text


def test_a_png_strip_of_a_long_recording_holds_few_frames_evenly_spaced(monkeypatch):
    """A strip shows STRIP_FRAMES frames: however many steps are recorded, record holds fewer than
    2 · thin_to of them, thinned so that they stay evenly spaced over the whole recording."""
    import tinyrl.record as rec
    from tinyrl.envs import make_env

    env, position = make_env("Pendulum-v1"), [-1]                # frame n of the recording: the n-th reset/step
    for name in ("reset", "step"):
        real = getattr(env, name)
        setattr(env, name, lambda *a, _real=real, **k: (position.__setitem__(0, position[0] + 1), _real(*a, **k))[1])
    monkeypatch.setattr(rec, "_render", lambda e: np.full((2, 2), position[0], np.int64))
    monkeypatch.setattr(rec, "_resized", lambda frame, scale: frame)
    frames = rec._episode_frames(env, lambda obs: np.zeros(1, np.float32), episodes=5, seed=0, max_steps=None,
                                 thin_to=8 * rec.STRIP_FRAMES)
    kept = [int(f[0, 0]) for f in frames]
    assert position[0] + 1 == 5 * 201 and 4 * rec.STRIP_FRAMES <= len(kept) < 16 * rec.STRIP_FRAMES, kept
    assert kept[0] == 0 and len(set(np.diff(kept).tolist())) == 1, f"kept frames not evenly spaced: {kept}"
    assert kept[-1] > 5 * 201 - 2 * (kept[1] - kept[0]), "the strip does not reach the end of the recording"


@pytest.mark.parametrize("key, flag", [("seed", "--seed"), ("env", "--env"), ("algo", "ALGO")])
def test_run_set_of_what_the_command_chooses_is_one_line_and_makes_nothing(tmp_path, capsys, key, flag):
    """--run-set seed=5 was once replaced by --seed's default in silence: a run of seed 0."""
    out = tmp_path / "run"
    line = _one_line_error(capsys, ["train", "td3", "--env", "Pendulum-v1", "--run-set", f"{key}=5", "--out", out,
                                    "--no-progress"])
    assert f"--run-set {key}" in line and flag in line, line
    assert not out.exists()


def test_bench_buffer_setting_is_one_line_naming_no_flag_bench_lacks(capsys):
    line = _one_line_error(capsys, ["bench", "td3", "--env", "Pendulum-v1", "--set", "buffer_size=1000", "--quick"])
    assert "--set buffer_size" in line and "--run-set" not in line and "drop it" in line, line

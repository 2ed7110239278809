"""plot, record and eval lose nothing and never show a traceback: an output is replaced atomically (a full
disk leaves the old PNG / GIF / JSON whole and no temporary file), a failed write names its file and
cause, record holds only the frames it keeps (scaled, uint8), and every out-of-range value is one line
(exit code 2) naming the value and its range, checked before anything large is allocated."""

import errno

import pytest

from tinyrl.checkpoint import load_npz, save_npz
from tinyrl.cli import main
from tinyrl.train import new_run, train

TINY = {"hidden": [8, 8], "start_steps": 100, "batch_size": 16}
ENOSPC = OSError(errno.ENOSPC, "No space left on device")
OLD = b"the old file, whole"


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A tiny finished Pendulum run, a policy whose metadata names env 5, and a progress.csv with a bad cell."""
    root = tmp_path_factory.mktemp("world")
    run = new_run("td3", "Pendulum-v1", root / "run", agent_overrides=TINY,
                  run_overrides={"steps": 400, "eval_every": 200, "eval_episodes": 1, "checkpoint_every": 200,
                                 "log_every": 100})
    train(run, progress=False)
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

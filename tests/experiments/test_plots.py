"""`sosf-plot` (``python -m torchrl_sosf.experiments.plots``): a real run's metrics.csv becomes
PNG plots."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import matplotlib.image
import pytest

from torchrl_sosf.experiments import TrainConfig, plots, run
from torchrl_sosf.experiments.plots import main, plot_comparison, plot_run, read_metrics


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    cfg = TrainConfig()
    cfg.env.num_envs = 16
    cfg.collector.total_frames, cfg.collector.frames_per_batch = 4 * 256, 256
    cfg.collector.init_random_frames = 512
    cfg.optim.updates_per_batch, cfg.optim.batch_size = 2, 32
    cfg.eval.interval_frames, cfg.eval.num_envs, cfg.eval.steps = 512, 4, 5
    cfg.output_dir, cfg.progress, cfg.logger.backend = str(out), False, "none"
    run(cfg)
    return out


def test_script_writes_the_standard_plots(run_dir, tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "torchrl_sosf.experiments.plots",  # sosf-plot's main (pyproject.toml)
            str(run_dir),
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    printed = [Path(line) for line in proc.stdout.split()]
    names = sorted(p.name for p in printed)
    assert names == ["diagnostics.png", "learning_curve.png", "losses.png", "success.png"]
    for p in printed:
        img = matplotlib.image.imread(p)
        assert p.parent == tmp_path and img.ndim == 3 and img.shape[0] > 200
        assert img[..., :3].std() > 0.01  # not a blank canvas


def test_read_metrics_matches_the_csv(run_dir):
    m = read_metrics(run_dir / "metrics.csv")
    rows = list(csv.DictReader(open(run_dir / "metrics.csv")))
    assert m["frames"] == [256.0, 512.0, 768.0, 1024.0]
    assert m["train/loss_psi"][1] == float(rows[1]["train/loss_psi"])
    # no update before init_random_frames: the first batch has no loss
    assert m["train/loss_psi"][0] != m["train/loss_psi"][0]  # nan


def test_default_out_dir_and_skips_empty_plots(tmp_path):
    (tmp_path / "metrics.csv").write_text("frames,train/reward_per_step\n10,-3\n20,-2\n")
    assert main([str(tmp_path)]) == 0
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == ["learning_curve.png"]


def test_success_plot_shows_goal_reached_and_return(tmp_path):
    (tmp_path / "metrics.csv").write_text(
        "frames,train/goal_reached,eval/goal_reached,train/episode_return\n"
        "10,0.1,nan,-2\n20,0.5,0.25,-1\n30,0.9,0.75,0\n"
    )
    paths = plot_run(tmp_path)
    assert [p.name for p in paths] == ["success.png"]
    img = matplotlib.image.imread(paths[0])
    assert img.shape[1] > 1.8 * img.shape[0]  # two panels side by side
    (tmp_path / "metrics.csv").write_text("frames,eval/goal_reached\n10,nan\n20,nan\n")
    with pytest.raises(ValueError, match="no reward or loss values"):
        plot_run(tmp_path)  # an all-nan column draws nothing


def test_bad_input_names_the_problem(tmp_path):
    with pytest.raises(FileNotFoundError, match="no metrics.csv"):
        plot_run(tmp_path)
    (tmp_path / "metrics.csv").write_text("frames,foo\n1,2\n")
    with pytest.raises(ValueError, match="no reward or loss values"):
        plot_run(tmp_path)


def test_comparison_draws_every_run_in_every_panel_it_logged(run_dir, tmp_path, monkeypatch):
    other = tmp_path / "linear"
    other.mkdir()
    (other / "metrics.csv").write_text(
        "frames,eval/goal_reached,eval/frames\n100,0.0,100\n200,0.5,200\n"
    )
    drawn = []
    real = plots._plot_series
    monkeypatch.setattr(
        plots,
        "_plot_series",
        lambda ax, frames, m, key, label: (
            drawn.append((key, label)) or real(ax, frames, m, key, label)
        ),
    )
    path = plot_comparison([run_dir, other / "metrics.csv"], tmp_path, labels=["so", "lin"])
    assert path == tmp_path / "comparison.png" and matplotlib.image.imread(path).ndim == 3
    # every panel draws every run that logged its series, and no other
    assert [k for k, lbl in drawn if lbl == "so"] == [k for k, _ in plots.COMPARISON_PANELS]
    assert [k for k, lbl in drawn if lbl == "lin"] == ["eval/goal_reached"]


def test_comparison_command_and_its_errors(run_dir, tmp_path, capsys):
    assert main([str(run_dir), str(run_dir), "--labels", "a", "b", "--out", str(tmp_path)]) == 0
    assert capsys.readouterr().out.split() == [str(tmp_path / "comparison.png")]
    assert main([str(run_dir), str(run_dir)]) == 2
    assert "--out: comparing runs needs an output folder" in capsys.readouterr().err
    assert main([str(run_dir), str(run_dir), "--labels", "a", "--out", str(tmp_path)]) == 2
    assert "labels: 1 labels for 2 runs" in capsys.readouterr().err
    (tmp_path / "metrics.csv").write_text("frames,train/loss_psi\n1,0.5\n")
    with pytest.raises(ValueError, match="none of the runs logged"):
        plot_comparison([tmp_path], tmp_path / "out")


@pytest.mark.parametrize(
    "content, message",
    [
        (None, "error: metrics: no metrics.csv at"),
        (b"\x00\x01garbage\xff\xfe\n\x00", "error: metrics: "),
        ("frames,foo\n1,2\n", "error: metrics: "),  # nothing to plot
    ],
)
def test_command_prints_one_error_line(tmp_path, content, message):
    if isinstance(content, bytes):
        (tmp_path / "metrics.csv").write_bytes(content)
    elif content is not None:
        (tmp_path / "metrics.csv").write_text(content)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "torchrl_sosf.experiments.plots",
            str(tmp_path / "nowhere") if content is None else str(tmp_path),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2, proc.stderr
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith(message) and "Traceback" not in proc.stderr, proc.stderr


def test_diagnostics_tick_labels_do_not_run_together():
    import matplotlib

    matplotlib.use("Agg")
    frames = [1024.0 * i for i in range(1, 294)]  # a 300k-frame run
    m = {"frames": frames, **{f"train/{k}": [0.5] * len(frames) for k in plots.DIAGNOSTIC_KEYS}}
    fig = plots._diagnostics_figure(m, plots.DIAGNOSTIC_KEYS)
    fig.tight_layout()
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        if not ax.axison:
            continue
        low, high = ax.get_xlim()
        shown = [
            (t.get_window_extent(renderer), t.get_text())
            for t, x in zip(ax.get_xticklabels(), ax.get_xticks())
            if t.get_text() and low <= x <= high
        ]
        assert len(shown) >= 2, ax.get_title()
        # neighbouring labels at least one character apart (at 100 dpi: 6 px)
        char = max(box.width / len(text) for box, text in shown)
        for (left, _), (right, _) in zip(shown, shown[1:]):
            assert right.x0 - left.x1 >= char, (ax.get_title(), [t for _, t in shown])
    import matplotlib.pyplot as plt

    plt.close(fig)

"""``cable-cosim plot`` and ``animate`` on the files of real runs: the figure drawn again is the run's, byte for
byte, from its CSV or its Parquet file; the animation has a frame every 1/fps s of animation, the arm where the
run's q puts it; a file without the needed columns, and an MP4 without ffmpeg, are one line and exit 2."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from PIL import Image

from master.results.csv_file import read_csv
from tests.integration.cli_process import cli

pytestmark = pytest.mark.fmu


@pytest.fixture(scope="module")
def runs(fmu_dir, tmp_path_factory):
    """A 1 s run with its figure (CSV), the same run as Parquet, and one written without plant.q."""
    out = tmp_path_factory.mktemp("look")
    base = ["run", "--stop-time", "1", "--fmu-dir", str(fmu_dir), "--out", str(out), "--progress", "off"]
    names = {}
    for kind, extra in (("csv", []), ("parquet", ["--format", "parquet", "--no-plot"]),
                        ("narrow", ["--variables", "controller.tau", "--no-plot"])):
        before = set(out.glob("*.json"))
        proc = cli(*base, *extra)
        assert proc.returncode == 0, proc.stderr
        (sidecar,) = set(out.glob("*.json")) - before
        meta = json.loads(sidecar.read_text())
        names[kind] = out / (meta.get("csv") or meta["parquet"])
    return out, names


def test_plot_draws_the_runs_figure_again_byte_for_byte_from_csv_and_parquet(runs, tmp_path):
    out, names = runs
    drawn = out / f"{names['csv'].stem}_tracking_error.png"
    for kind in ("csv", "parquet"):
        proc = cli("plot", str(names[kind]), "--out", str(tmp_path / kind))
        assert proc.returncode == 0, proc.stderr
        again = tmp_path / kind / f"{names[kind].stem}_tracking_error.png"
        assert again.read_bytes() == drawn.read_bytes(), kind
    assert cli("plot", str(names["csv"])).returncode == 0  # beside the data: the run's own figure, replaced
    assert drawn.read_bytes() == (tmp_path / "csv" / drawn.name).read_bytes()


def test_plot_and_animate_need_their_columns(runs, tmp_path):
    _, names = runs
    for command in ("plot", "animate"):
        proc = cli(command, str(names["narrow"]), "--out", str(tmp_path / ("x.gif" if command == "animate" else "x")))
        assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
        assert proc.stderr.startswith(f"error: {names['narrow'].name} has no column ") and \
            "(written with --variables controller.tau)" in proc.stderr
    proc = cli("plot", str(tmp_path / "none.csv"))
    assert proc.returncode == 2 and proc.stderr.startswith("error: ") and proc.stderr.count("\n") == 1


def test_the_animation_has_a_frame_per_step_of_time_and_the_arm_where_q_puts_it(runs, tmp_path):
    from master.results.animation import ArmFigure, arm_points

    _, names = runs
    gif = tmp_path / "arm.gif"
    proc = cli("animate", str(names["csv"]), "--out", str(gif), "--fps", "10", "--speed", "0.5")
    assert proc.returncode == 0, proc.stderr
    assert "21 frames at 10 frames/s" in proc.stdout  # 1 s at half speed: 2 s of animation
    df = read_csv(names["csv"])
    meta = json.loads(names["csv"].with_suffix(".json").read_text())
    plant = meta["parameters"]["plant"]
    reference = ArmFigure(plant["l1"], plant["l2"], "layout")  # the same axes: data to pixel coordinates
    reference.prepare()  # drawn once: the equal aspect sets the axes' box
    ax = reference.fig.axes[0]
    with Image.open(gif) as im:
        assert im.n_frames == 21 and im.info["duration"] == 100 and im.size == (400, 400)
        for frame in (0, 20):
            im.seek(frame)
            pixels = np.asarray(im.convert("RGB"), dtype=int)
            row = df.iloc[frame * 50]  # frame i at t = i 0.5 s / 10
            x1, y1, x2, y2 = arm_points(row["plant.q[1]"], row["plant.q[2]"], plant["l1"], plant["l2"])
            for x, y in ((x1 / 2, y1 / 2), ((x1 + x2) / 2, (y1 + y2) / 2), ((x1 + 3 * x2) / 4, (y1 + 3 * y2) / 4)):
                # the links' middles and a point of link 2 near the end effector (the joints are white circles)
                px, py = ax.transData.transform((float(x), float(y)))
                i, j = 400 - int(round(py)), int(round(px))
                patch = pixels[i - 1: i + 2, j - 1: j + 2]
                blue = np.abs(patch - np.array([0x00, 0x72, 0xB2])).sum(axis=2).min()
                assert blue < 60, (frame, x, y, patch)


@pytest.mark.skipif(shutil.which("ffmpeg") is not None, reason="ffmpeg is on PATH here")
def test_an_mp4_without_ffmpeg_is_one_clear_line(runs, tmp_path):
    _, names = runs
    proc = cli("animate", str(names["csv"]), "--out", str(tmp_path / "arm.mp4"))
    assert proc.returncode == 2 and proc.stderr == (f"error: --out {tmp_path / 'arm.mp4'} needs ffmpeg, which is not "
                                                    f"on PATH: install ffmpeg, or write a GIF (--out "
                                                    f"{tmp_path / 'arm.gif'})\n")


@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="ffmpeg is not on PATH")
def test_an_mp4_where_ffmpeg_is_there(runs, tmp_path):
    _, names = runs
    proc = cli("animate", str(names["parquet"]), "--out", str(tmp_path / "arm.mp4"), "--fps", "10")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "arm.mp4").stat().st_size > 1000

"""The pictures of a run (issue #15): initial.png, final.png and the animation in the run folder, showing the
robot and the target; `dualarm-hil render`; no GL is one line, never a failed run. Rendered headless with
Mesa's EGL here; skipped (with the reason) only where no GL backend works."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from dualarm_hil.cli import main
from dualarm_hil.render import launch, worker
from dualarm_hil.render.encode import default_format
from dualarm_hil.render.launch import NO_GL_HINT, RenderOptions, render_run
from dualarm_hil.render.scene import TARGET_COLUMNS, RunScene
from dualarm_hil.system.config import RunConfig
from dualarm_hil.system.lockstep_run import run_capture
from dualarm_hil.system.recorder import COLUMNS
from dualarm_hil.system.run_summary import write_run_folder

#: The sky's gradient ends (plant.visuals.add_scene), 0..255: a pixel near the segment between them is background.
SKY = np.array([[0.04, 0.05, 0.10], [0.32, 0.40, 0.58]]) * 255
#: The caption's corner, left out of the comparisons (its numbers change).
CAPTION = (slice(0, 90), slice(0, 330))


def foreground(img: np.ndarray) -> np.ndarray:
    """Pixels farther than 12 (of 255) from the sky's colour segment."""
    a, b = SKY
    x = img[..., :3].astype(float)
    s = np.clip(((x - a) @ (b - a)) / ((b - a) @ (b - a)), 0.0, 1.0)
    return np.linalg.norm(x - (a + s[..., None] * (b - a)), axis=-1) > 12.0


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 6 s dual run (the arms are well on their way) with its pictures, as `dualarm-hil run` writes them."""
    out = tmp_path_factory.mktemp("render") / "run"
    result = run_capture(RunConfig(case="dual", t_max_s=6.0), out_dir=out, plots=False, render=True)
    if "notes" in result.summary and NO_GL_HINT in result.summary["notes"]:
        pytest.skip("no headless GL backend (EGL, OSMesa) on this machine")
    return out


def animation_frames(path: Path) -> tuple[int, tuple[int, int]]:
    """Frame count and size of a GIF (Pillow) or an MP4 (imageio-ffmpeg's ffmpeg)."""
    if path.suffix == ".mp4":
        import imageio_ffmpeg  # type: ignore[import-not-found]

        reader = imageio_ffmpeg.read_frames(str(path))
        meta = next(reader)
        frames = sum(1 for _ in reader)
        return frames, tuple(meta["size"])
    with Image.open(path) as gif:
        return gif.n_frames, gif.size


def test_run_folder_gets_initial_final_and_a_10_fps_animation(run_folder: Path) -> None:
    summary = (run_folder / "summary.json").read_text()
    assert "pictures" not in summary  # no note
    anim = f"capture.{default_format()}"  # capture.mp4 where imageio-ffmpeg is installed, else capture.gif
    for name in ("initial.png", "final.png", anim):
        assert (run_folder / name).stat().st_size > 1000, name
    assert not (run_folder / f"capture.{'gif' if anim.endswith('mp4') else 'mp4'}").exists()
    assert animation_frames(run_folder / anim) == (len(RunScene.load(run_folder).frame_times(10.0)), (640, 480))
    assert len(RunScene.load(run_folder).frame_times(10.0)) == 61


def test_render_command_writes_an_mp4_with_every_frame(run_folder: Path, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("imageio_ffmpeg", reason="the MP4 path needs imageio-ffmpeg")
    folder = tmp_path / "copy"
    shutil.copytree(run_folder, folder)
    assert main(["render", str(folder), "--size", "160x120", "--fps", "2", "--format", "mp4"]) == 0
    assert capsys.readouterr().out.split()[-1] == str(folder / "capture.mp4")
    assert animation_frames(folder / "capture.mp4") == (13, (160, 120))  # 0..5.5 s at 2 frames/s, and 6 s


def test_render_command_asks_for_imageio_ffmpeg_when_mp4_cannot_be_written(
        run_folder: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    from dualarm_hil.render import encode

    monkeypatch.setattr(encode, "mp4_available", lambda: False)
    assert main(["render", str(run_folder), "--format", "mp4"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install imageio-ffmpeg" in err[0]
    assert encode.default_format() == "gif"


@pytest.mark.parametrize("name", ["initial.png", "final.png"])
def test_pictures_show_robot_and_target_in_a_sensible_share_of_the_image(run_folder: Path, name: str) -> None:
    img = np.asarray(Image.open(run_folder / name))
    share = foreground(img).mean()
    assert 0.02 < share < 0.80, share


def _changed(folder: Path, stills: tuple[str, str] = ("initial.png", "final.png")) -> np.ndarray:
    """Pixels (outside the caption) that differ by more than 30 of 255 between the two stills."""
    first, last = (np.asarray(Image.open(folder / n))[..., :3].astype(int) for n in stills)
    changed = np.abs(first - last).max(axis=-1) > 30
    changed[CAPTION] = False
    moving_parts = foreground(first) | foreground(last)
    assert changed[moving_parts].sum() >= 0.97 * changed.sum()  # only things changed: the sky stayed put
    return changed


def test_final_differs_from_initial_where_the_arms_moved(run_folder: Path, tmp_path: Path) -> None:
    changed = _changed(run_folder)
    assert changed.mean() > 0.003
    # the same run with the joints held at their first sample: only the base and target move
    still = tmp_path / "arms-still"
    shutil.copytree(run_folder, still)
    scene = RunScene.load(still)
    table = scene.table.copy()
    joints = [scene.columns[f"theta_{k}{i}_rad"] for k in "ab" for i in range(1, 7)]
    table[:, joints] = table[0, joints]
    header = (still / "trajectories.csv").read_text().split("\n", 1)[0]
    np.savetxt(still / "trajectories.csv", table, delimiter=",", header=header, comments="", fmt="%.9g")
    assert render_run(still, RenderOptions(format="png")).note is None
    without_arms = _changed(still)
    arms_own = changed != without_arms  # what changes only because the joints turned
    assert arms_own.mean() > 0.003, arms_own.mean()


def test_no_gl_backend_is_one_line_and_a_note_never_a_failed_run(run_folder: Path, tmp_path: Path,
                                                                  monkeypatch: pytest.MonkeyPatch,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "copy"
    shutil.copytree(run_folder, folder)
    for name in ("initial.png", "final.png", f"capture.{default_format()}"):
        (folder / name).unlink()
    monkeypatch.setattr(launch, "worker_command",  # every backend's worker finds no GL context
                        lambda *_a: [sys.executable, "-c", f"import sys; sys.exit({worker.NO_GL})"])
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    summary = {"case": "dual", "capture_time_by_arm_s": {}}
    table = np.loadtxt(folder / "trajectories.csv", delimiter=",", skiprows=1)
    files = write_run_folder(folder, summary, table, plots=False, render=True)
    assert summary["notes"] == [NO_GL_HINT] and "apt-get install libegl-mesa0" in NO_GL_HINT
    assert '"notes"' in (folder / "summary.json").read_text()
    assert not any(p.suffix in (".png", ".gif", ".mp4") for p in files)
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"dualarm-hil: {NO_GL_HINT}"]


def test_worker_says_no_gl_when_the_renderer_cannot_start(run_folder: Path, monkeypatch: pytest.MonkeyPatch,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    import mujoco

    def refuse(*_a: object, **_k: object) -> None:
        raise RuntimeError("gladLoadGL error")

    monkeypatch.setattr(mujoco, "Renderer", refuse)
    assert worker.main([str(run_folder), "--format", "png"]) == worker.NO_GL
    assert capsys.readouterr().err.strip().splitlines() == ["no OpenGL context: RuntimeError: gladLoadGL error"]


def test_a_render_that_raises_becomes_a_note(run_folder: Path, tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    def boom(*_a: object, **_k: object) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(launch, "render_run", boom)
    folder = tmp_path / "copy"
    shutil.copytree(run_folder, folder)
    summary = {"case": "dual", "capture_time_by_arm_s": {}}
    write_run_folder(folder, summary, np.zeros((2, len(COLUMNS))), plots=False, render=True)
    assert summary["notes"] == ["pictures failed: OSError: disk full"]


def test_render_command_rerenders_another_camera_and_size(run_folder: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["render", str(run_folder), "--camera", "arm_b", "--size", "160x120", "--fps", "1",
                 "--format", "gif"]) == 0
    assert capsys.readouterr().out.split() == [str(run_folder / n) for n in
                                               ("initial-arm_b.png", "final-arm_b.png", "capture-arm_b.gif")]
    assert Image.open(run_folder / "final-arm_b.png").size == (160, 120)
    with Image.open(run_folder / "capture-arm_b.gif") as gif:
        assert gif.n_frames == 7  # 0..5 s at 1 frame/s and the last sample (6 s)


@pytest.mark.parametrize("argv", [
    ["render", "/nonexistent/run"],
    ["render", "{tmp}"],  # a folder, but not a run folder
    ["render", "{run}", "--fps", "nan"],
    ["render", "{run}", "--fps", "0"],
    ["render", "{run}", "--fps", "1e400"],
    ["render", "{run}", "--size", "640"],
    ["render", "{run}", "--size", "10x10"],
    ["render", "{run}", "--size", "4000x3000"],
    ["render", "{run}", "--camera", "moon"],
    ["render", "{run}", "--format", "avi"],
])
def test_render_command_refuses_bad_input_in_one_line(argv: list[str], run_folder: Path, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    argv = [a.format(tmp=tmp_path, run=run_folder) for a in argv]
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_run_with_no_render_writes_no_pictures(tmp_path: Path) -> None:
    assert main(["run", "--t-max", "0.5", "--out", str(tmp_path), "--no-render", "--no-plots", "--json"]) in (0, 3)
    assert (tmp_path / "summary.json").exists()
    assert not list(tmp_path.glob("*.png")) and not list(tmp_path.glob("capture.*"))


def test_render_command_cameras_and_size_limit_are_the_models() -> None:
    from dualarm_hil.cli import render as cli_render
    from dualarm_hil.plant.visuals import CAMERAS, MAX_SIZE

    assert cli_render.CAMERAS == CAMERAS and cli_render.MAX_SIZE == MAX_SIZE


def test_a_table_without_target_columns_moves_the_target_at_its_constant_velocity(run_folder: Path) -> None:
    scene = RunScene.load(run_folder)
    keep = [i for i, name in enumerate(COLUMNS) if name not in TARGET_COLUMNS]
    summary = json.loads((run_folder / "summary.json").read_text())  # its config has the target's velocity
    old = RunScene.from_table(scene.table[:, keep], [COLUMNS[i] for i in keep], summary)
    # no capture yet: the recorded target and the drifting one agree, to the recorder's one-plant-step lag and
    # the precession the constant-ω drift leaves out (ω is not along a principal axis): far below a pixel
    for t in (0.0, 3.0, 6.0):
        np.testing.assert_allclose(old.pose(t).target_position, scene.pose(t).target_position, atol=1e-4)
        np.testing.assert_allclose(old.pose(t).target_attitude, scene.pose(t).target_attitude, atol=1e-3)


def test_render_run_of_a_folder_that_is_not_a_run_is_a_note(tmp_path: Path) -> None:
    outcome = render_run(tmp_path, RenderOptions(format="png"))
    assert outcome.files == [] and outcome.note is not None and "not a run folder" in outcome.note


def test_a_long_run_gets_at_most_max_frames(run_folder: Path, tmp_path: Path) -> None:
    long = tmp_path / "long"
    shutil.copytree(run_folder, long)
    scene = RunScene.load(long)
    table = np.repeat(scene.table[-1:], 2001, axis=0)
    table[:, 0] = np.linspace(0.0, 200.0, 2001)  # 200 s: 2001 frames at 10 frames/s
    header = (long / "trajectories.csv").read_text().split("\n", 1)[0]
    np.savetxt(long / "trajectories.csv", table, delimiter=",", header=header, comments="", fmt="%.9g")
    totals: set[int] = set()
    outcome = render_run(long, RenderOptions(width=32, height=24), progress=lambda _done, total: totals.add(total))
    assert outcome.note is None
    assert totals == {worker.MAX_FRAMES + 1 + 2}  # 0..200 s at 4.5 frames/s, the last sample, and the 2 stills


#: Run in a GL subprocess (MUJOCO_GL must be set before mujoco is imported): per part, the pixels of the
#: overview camera's segmentation image that show it, at the first and the last sample of a run folder.
VISIBLE_PARTS = """
import json, sys
from pathlib import Path
import mujoco
from dualarm_hil.plant.mjcf import BASE_BODY, TARGET_BODY, link_body
from dualarm_hil.render.frames import FrameRenderer
from dualarm_hil.render.scene import RunScene
scene = RunScene.load(Path(sys.argv[1]))
r = FrameRenderer(scene, camera="overview", width=320, height=240)
m = r.model
parts = {"base": [BASE_BODY], "target": [TARGET_BODY]}
parts.update({f"arm_{k}_link_{i}": [link_body(k, i)] for k in "ab" for i in range(1, 7)})
owner = {m.body(name).id: part for part, names in parts.items() for name in names}
r.renderer.enable_segmentation_rendering()
out = {}
for t in (0.0, scene.t_end):
    r.pose(scene.pose(t))
    r.renderer.update_scene(r.data, camera="overview")
    seg = r.renderer.render()
    counts = dict.fromkeys(parts, 0)
    for gid, kind in seg.reshape(-1, 2):
        if kind == int(mujoco.mjtObj.mjOBJ_GEOM) and gid >= 0:
            part = owner.get(int(m.geom_bodyid[gid]))
            if part is not None:
                counts[part] += 1
    out[repr(t)] = counts
print(json.dumps(out))
"""


@pytest.mark.parametrize("case", ["dual", "balance"])
def test_overview_shows_base_target_and_both_arms_beyond_the_shoulder(case: str, tmp_path: Path) -> None:
    import subprocess

    out = tmp_path / case
    run_capture(RunConfig(case=case, t_max_s=4.0), out_dir=out, plots=False, render=False)
    proc = subprocess.run([sys.executable, "-c", VISIBLE_PARTS, str(out)], env=launch._env("egl"),
                          capture_output=True, text=True, timeout=300)
    if proc.returncode != 0 and ("OpenGL" in proc.stderr or "EGL" in proc.stderr):
        pytest.skip(f"no EGL context: {proc.stderr.strip().splitlines()[-1]}")
    assert proc.returncode == 0, proc.stderr
    for t, counts in json.loads(proc.stdout).items():
        # a link capsule 4 cm thick at ~6 m covers ~30 pixels of a 320x240 image; hidden or out of frame: ~0
        # (case balance's arm-b shoulder drum, link 1, sits behind the base's far corner: 0 pixels)
        hidden = {part: n for part, n in counts.items() if n < 8 and not part.endswith("_link_1")}
        assert not hidden, (case, t, hidden)


def test_run_reports_each_picture_as_it_is_drawn(tmp_path: Path) -> None:
    calls: list[tuple[int, int]] = []
    result = run_capture(RunConfig(case="dual", t_max_s=1.0), out_dir=tmp_path, plots=False, render=True,
                         render_progress=lambda done, total: calls.append((done, total)))
    if NO_GL_HINT in result.summary.get("notes", []):
        pytest.skip("no headless GL backend (EGL, OSMesa) on this machine")
    total = len(RunScene.load(tmp_path).frame_times(10.0)) + 2  # the animation's frames and the two stills
    assert calls == [(i, total) for i in range(1, total + 1)]


def test_run_progress_gives_way_to_the_pictures_bar() -> None:
    import io

    from rich.console import Console

    from dualarm_hil.cli.run_progress import RunProgress

    buf = io.StringIO()
    console = Console(file=buf, force_terminal=True, width=100)
    with RunProgress(console, "case dual", 10.0) as bar:
        bar.time(4.0, 10.0)
        bar.bar.refresh()
        assert "4.0/10 simulated s" in buf.getvalue() and "frames" not in buf.getvalue()
        bar.pictures(3, 12)
        bar.bar.refresh()
        tail = buf.getvalue().rsplit("case dual", 1)[-1]
        assert "3/12 frames" in tail and "pictures" in tail
    quiet = RunProgress(Console(file=io.StringIO()), "case dual", 10.0)  # not a terminal: drawn nowhere
    assert quiet.bar.disable

"""meshcat: the scene matches the model, the HTML export is self-contained and plays in a real
browser, and the server starts and stops cleanly."""

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from tests.support.cli import in_process

meshcat = pytest.importorskip("meshcat")

from maglev.sim.config import RunConfig  # noqa: E402
from maglev.sim.runner import run  # noqa: E402
from maglev.twin.model import load_model  # noqa: E402
from maglev.view import MaglevScene, MeshcatServer, SceneGeometry, build_animation, export_html  # noqa: E402

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",
]


class Recorder:
    """A stand-in visualizer that records what the scene sends."""

    def __init__(self, path=(), log=None):
        self.path, self.log = path, ({} if log is None else log)

    def __getitem__(self, name):
        return Recorder(self.path + (name,), self.log)

    def set_object(self, geometry, material=None):
        self.log["/".join(self.path)] = geometry

    def set_transform(self, matrix=None):
        pass

    def set_property(self, *args):
        pass


def test_scene_geometry_is_the_models():
    model = load_model()
    log = {}
    MaglevScene(Recorder(log=log), model)
    for name in ("core", "coil", "post"):
        geom = model.geom(name)
        cylinder = log[f"maglev/{name}"]
        assert cylinder.radiusTop == pytest.approx(geom.size[0]) and cylinder.radiusBottom == pytest.approx(
            geom.size[0]
        )
        assert cylinder.height == pytest.approx(2 * geom.size[1])
    assert log["maglev/ball"].radius == pytest.approx(model.geom("ball").size[0])
    assert log["maglev/ghost"].radius == pytest.approx(model.geom("ball").size[0])


def test_ball_height_follows_the_gap():
    geo = SceneGeometry.from_model(load_model())
    # the ball's top is `gap` below the magnet face
    for gap in (0.0, 0.006, 0.014):
        assert geo.ball_z_m(gap) + geo.ball_radius_m == pytest.approx(geo.face_z_m - gap, abs=1e-12)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    result = run(RunConfig(controller="eimc", duration_s=4.0), progress=False)
    with MeshcatServer() as server:
        scene = MaglevScene(server.vis, load_model())
        server.vis.set_animation(build_animation(scene, result), play=True)
        html = export_html(server.vis, result)
    path = tmp_path_factory.mktemp("view") / "replay.html"
    path.write_text(html)
    return path, result


def test_exported_html_is_self_contained(exported):
    path, _ = exported
    html = path.read_text()
    assert not re.search(r"<script[^>]+src\s*=\s*[\"']?https?://", html, re.I)
    assert not re.search(r"<link[^>]+href\s*=\s*[\"']?https?://", html, re.I)
    bundled = os.path.join(os.path.dirname(meshcat.__file__), "viewer", "dist", "main.min.js")
    assert len(html) > os.path.getsize(bundled)  # the viewer itself, and the scene on top
    assert "maglev-overlay" in html
    # the overlay is the package's file, filled in: no placeholder is left
    overlay = resources.files("maglev.view").joinpath("overlay.html").read_text()
    assert overlay.count("__DATA__") == 1 and overlay.count("__WINDOW__") == 1
    assert "__DATA__" not in html and "__WINDOW__" not in html
    assert overlay.split("__DATA__")[0] in html  # the script itself, up to its data


def _grey_pixels(image: np.ndarray) -> np.ndarray:
    """The steel ball: light and unsaturated (the background is blue, the coil copper, the post black)."""
    r, g, b = (image[..., i].astype(int) for i in range(3))
    return (r > 140) & (np.abs(r - g) < 25) & (np.abs(g - b) < 35)


@pytest.mark.skipif(CHROMIUM is None, reason="no Chromium installed (Debian package 'chromium')")
def test_a_real_browser_plays_the_replay_offline(exported, tmp_path):
    playwright = pytest.importorskip("playwright.sync_api")
    path, result = exported
    requests = []
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS[1:])
        page = browser.new_page(viewport={"width": 900, "height": 700})
        page.on("request", lambda request: requests.append(request.url))
        page.goto(path.as_uri())
        page.wait_for_timeout(1200)
        first = page.screenshot()
        page.wait_for_timeout(1500)
        second = page.screenshot()
        browser.close()
    assert requests and all(url.startswith(("file:", "data:", "blob:")) for url in requests), requests
    from io import BytesIO

    from PIL import Image

    a = np.asarray(Image.open(BytesIO(first)).convert("RGB"))
    b = np.asarray(Image.open(BytesIO(second)).convert("RGB"))
    height, width, _ = a.shape
    # the ball hangs on the vertical axis of the scene, between the magnet and the post
    centre = _grey_pixels(a[:, width // 2 - 40 : width // 2 + 40])
    assert centre.sum() > 200, "no steel-coloured pixels where the ball should be"
    assert _grey_pixels(a[height // 5 :, : width // 4]).sum() < 50  # (the right side holds the strip chart)
    scene_region = (slice(150, None), slice(0, width // 2))  # below the text overlay, left of the chart
    assert np.mean(np.any(a[scene_region] != b[scene_region], axis=-1)) > 0.0005, "the frame did not change"
    # the strip chart beside the scene: drawn (dark curves on its light ground), and moving with the clock
    chart = (slice(60, 380), slice(width - width // 3, width - 20))
    assert np.mean(a[chart].max(axis=-1) < 120) > 0.002, "no curves in the strip chart"
    assert np.any(a[chart] != b[chart]), "the strip chart did not move"


def test_starting_and_stopping_the_server_twice_leaves_no_process():
    pids = []
    for _ in range(2):
        with MeshcatServer() as server:
            pids.append(server.pid)
            assert server.url.startswith("http://127.0.0.1:")
    time.sleep(0.2)
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_view_without_meshcat_keeps_the_results(tmp_path):
    """meshcat missing: a clear message, a non-zero exit, and the run's results written."""
    blocker = tmp_path / "block"
    blocker.mkdir()
    (blocker / "meshcat.py").write_text("raise ImportError('meshcat is blocked for this test')\n")
    env = dict(os.environ, PYTHONPATH=f"{blocker}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "maglev", "view", "servo", "--duration", "1", "--no-wait", "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        env=env,
    )
    assert proc.returncode == 3
    assert "meshcat" in proc.stderr and "Traceback" not in proc.stderr
    assert (out / "metrics.json").exists() and (out / "trace.csv").exists()


def test_a_lost_ball_is_shown_up_to_the_loss(tmp_path):
    result = run(
        RunConfig(
            controller="imc",
            controller_params={"design_gap_mm": 9.0},
            reference="setpoint",
            initial="levitating",
            ideal_sensor=True,
            duration_s=3.0,
            disturbance="output",
            disturbance_output_mm=0.01,
            disturbance_start_s=0.5,
            disturbance_end_s=0.6,
        ),
        progress=False,
    )
    assert result.outcome.status.value != "ok"
    with MeshcatServer() as server:
        scene = MaglevScene(server.vis, load_model())
        animation = build_animation(scene, result)
    last_frame = max(
        key["time"]
        for clip in animation.clips.values()
        for track in clip.tracks.values()
        for key in track.lower()["keys"]
    )
    assert last_frame == round(result.trace["time_s"][-1] * 30)


def test_live_view_is_paced_to_real_time(tmp_path):
    """--live draws while simulating, never ahead of the wall clock: 1 s simulated takes ≥ 1 s."""
    out = tmp_path / "live"
    proc = in_process("view", "servo", "--live", "--duration", "1", "--no-wait", "--out", out, "--quiet")
    assert proc.returncode == 0, proc.stderr
    import json

    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["wall_time_s"] >= 0.95 and metrics["status"] == "ok"


def test_png_frames_from_mujocos_renderer(tmp_path):
    """``--png`` renders with MuJoCo's own Renderer on EGL (software, no GPU needed)."""
    out = tmp_path / "png"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "maglev",
            "view",
            "servo",
            "--duration",
            "0.3",
            "--no-wait",
            "--png",
            str(out),
            "--out",
            str(tmp_path / "run"),
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    if proc.returncode != 0 and ("EGL" in proc.stderr or "gladLoadGL" in proc.stderr):
        pytest.skip(f"no EGL on this machine: {proc.stderr.strip().splitlines()[-1]}")
    assert proc.returncode == 0, proc.stderr
    frames = sorted(out.glob("frame_*.png"))
    assert len(frames) == 4  # 0.3 s at 10 fps, and the last sample
    from PIL import Image

    image = np.asarray(Image.open(frames[0]).convert("RGB"))
    assert image.shape == (480, 640, 3) and image.std() > 5  # a picture, not a blank frame


# ---- the viewer's server: loopback only, and it ends with its parent ----------------------------
def _maglev_view(*args, cwd):
    return subprocess.Popen(
        [sys.executable, "-m", "maglev", "view", "servo", "--duration", "0.5", "--quiet", "--out", "v", *args],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _serving_port(proc) -> int:
    """The web port, once the run is written and the replay is being served."""
    port = None
    for line in proc.stdout:
        if "meshcat: open" in line:
            port = int(re.search(r":(\d+)/", line).group(1))
        if line.startswith("serving") and port:
            return port
    raise AssertionError(f"not serving: {proc.stderr.read()}")


def _listening(port: int) -> list[str]:
    """The local addresses of the sockets listening on ``port`` (hex, as /proc/net/tcp* has them)."""
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            address, hex_port = fields[1].rsplit(":", 1)
            if fields[3] == "0A" and int(hex_port, 16) == port:
                out.append(address)
    return out


def _ppid(pid: int) -> int | None:
    try:
        return int(open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[1])
    except (OSError, IndexError):
        return None


def _children(pid: int) -> list[int]:
    return [int(p) for p in os.listdir("/proc") if p.isdigit() and _ppid(int(p)) == pid]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_the_viewer_listens_on_loopback_only_and_dies_with_its_parent(tmp_path, sig):
    proc = _maglev_view(cwd=tmp_path)
    try:
        port = _serving_port(proc)
        children = _children(proc.pid)
        assert children, "the viewer's server is a child process"
        addresses = _listening(port)
        assert addresses and set(addresses) == {"0100007F"}, addresses  # 127.0.0.1, and not 0.0.0.0 or ::
        proc.send_signal(sig)
        proc.wait(timeout=20)
        deadline = time.monotonic() + 10
        while [c for c in children if _ppid(c) is not None] and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [c for c in children if _ppid(c) is not None], "the server outlived its parent"
        assert not _listening(port), "the port is still taken"
        if sig == signal.SIGTERM:
            assert proc.returncode == 128 + signal.SIGTERM and "Traceback" not in proc.stderr.read()
            assert (tmp_path / "v" / "metrics.json").exists()  # the run finished before the serving
    finally:
        proc.kill()
        proc.communicate()


def test_a_file_export_ends_the_command_and_a_run_directory_replays(tmp_path):
    made = in_process("run", "servo", "--controller", "piv", "--duration", "1", "--quiet", "--out", "r", cwd=tmp_path)
    assert made.returncode == 0, made.stderr
    replay = in_process("view", "r", "--html", "replay.html", cwd=tmp_path)  # no --no-wait: it must end by itself
    assert replay.returncode == 0, replay.stderr
    assert "meshcat: open" not in replay.stdout  # nothing is served: no address to open
    html = (tmp_path / "replay.html").read_text()
    assert "PIV" in html and "maglev-chart" in html
    import json

    recorded = np.genfromtxt(tmp_path / "r" / "trace.csv", delimiter=",", names=True)
    data = json.loads(re.search(r"var d = (\{.*?\}), windowS", html).group(1))
    # the strip chart's window: the 1 s run whole, not a 6 s axis four fifths empty
    assert float(re.search(r"windowS = ([0-9.e+-]+);", html).group(1)) == pytest.approx(1.0, abs=2e-3)
    assert data["gap_mm"][0] == pytest.approx(recorded["gap_mm"][0], abs=1e-4)  # that run's trace, not a new one

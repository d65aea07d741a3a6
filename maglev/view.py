"""``maglev view``: the ball in 3D with meshcat, live or replayed, and a standalone HTML export.

The scene is drawn from the compiled MJCF model itself (geometry read from ``mjModel`` by
name, at true scale, in metres): the electromagnet's core and coil, the post and the ball at
its true gap.  A translucent ghost ball shows the reference, a bar beside the coil the coil
current (0–3 A), an arrow above the ball the magnetic force F = K_m·I²/(2·x_b²).  The time and
the key numbers (gap, reference, current) are a text panel in the live view and an overlay
in the exported HTML, where they follow the animation's clock.
"""

from __future__ import annotations

import contextlib
import io
import json
import select
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from maglev.processes import die_with_parent, signals_end_the_run
from maglev.twin import reference as physics
from maglev.twin.params import BALL_BODY, BALL_GEOM, COIL_GEOM, CORE_GEOM, GAP_JOINT, POST_GEOM, PlantParams

if TYPE_CHECKING:
    import meshcat

    from maglev.sim.runner import RunResult

FPS = 30
LOOPBACK = "127.0.0.1"
#: the camera's distance per metre of apparatus height: meshcat's 75° field of view shows
#: 2·tan(37.5°) = 1.53 times the distance, so 1.0 leaves a 50 % margin around it
CAMERA_DISTANCE_PER_M = 1.0
#: the strip chart of the HTML replay shows this much of the past [s]
CHART_WINDOW_S = 6.0
BAR_HEIGHT_M = 0.05  # the current bar at 3 A
BAR_FULL_SCALE_A = 3.0
ARROW_M_PER_N = 0.02  # force arrow: 2 cm per newton (the ball's weight, 0.67 N, is 13 mm)
COLOURS = {
    "core": 0x59595F,
    "coil": 0xB87333,
    "post": 0x141414,
    "ball": 0xC0C0C8,
    "ghost": 0x3C8CFF,
    "bar": 0xFF5500,
    "arrow": 0xFFD000,
}


class ViewerUnavailable(RuntimeError):
    """meshcat is missing or its server cannot start."""


@dataclass(frozen=True)
class SceneGeometry:
    """The sizes and places meshcat draws, read from the model (metres)."""

    core: tuple  # (radius, half-length, centre z)
    coil: tuple
    post: tuple
    ball_radius_m: float
    ball_rest_z_m: float  # the ball's centre with the joint at its reference
    joint_ref_m: float
    joint_axis_z: float

    @classmethod
    def from_model(cls, model) -> SceneGeometry:
        def cylinder(name):
            geom = model.geom(name)
            return float(geom.size[0]), float(geom.size[1]), float(geom.pos[2])

        joint = model.joint(GAP_JOINT)
        return cls(
            core=cylinder(CORE_GEOM),
            coil=cylinder(COIL_GEOM),
            post=cylinder(POST_GEOM),
            ball_radius_m=float(model.geom(BALL_GEOM).size[0]),
            ball_rest_z_m=float(model.body(BALL_BODY).pos[2]),
            joint_ref_m=float(model.qpos0[joint.qposadr[0]]),
            joint_axis_z=float(joint.axis[2]),
        )

    def ball_z_m(self, gap_m):
        """The ball's centre height for a gap (the slide joint's position is the gap)."""
        return self.ball_rest_z_m + self.joint_axis_z * (np.asarray(gap_m) - self.joint_ref_m)

    @property
    def face_z_m(self) -> float:
        return self.core[2] - self.core[1]


def _translation(x, y, z):
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


# meshcat's cylinders lie along y; the model's along z
_Y_TO_Z = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]], dtype=float)


class MaglevScene:
    """The meshcat scene of one model, driven by gap, reference and current."""

    def __init__(self, vis, model):
        import meshcat.geometry as g

        self.g = g
        self.vis = vis
        self.geometry = SceneGeometry.from_model(model)
        self.params = PlantParams.from_model(model)
        geo = self.geometry
        root = vis["maglev"]
        for name, (radius, half, z), opacity in (
            ("core", geo.core, 1.0),
            ("coil", geo.coil, 0.55),
            ("post", geo.post, 1.0),
        ):
            root[name].set_object(
                g.Cylinder(2 * half, radius),
                g.MeshPhongMaterial(color=COLOURS[name], opacity=opacity, transparent=opacity < 1),
            )
            root[name].set_transform(_translation(0, 0, z) @ _Y_TO_Z)
        root["ball"].set_object(
            g.Sphere(geo.ball_radius_m), g.MeshPhongMaterial(color=COLOURS["ball"], reflectivity=0.8)
        )
        root["ghost"].set_object(
            g.Sphere(geo.ball_radius_m), g.MeshPhongMaterial(color=COLOURS["ghost"], opacity=0.3, transparent=True)
        )
        # the current bar and the force arrow's shaft: unit shapes standing on z = 0 inside a
        # "scaled" node whose z scale is the quantity (a transform or an animated property)
        bar_x = geo.coil[0] + 0.008
        bar = root["current_bar"]
        bar.set_transform(_translation(bar_x, 0, geo.face_z_m))
        bar["scaled"]["box"].set_object(g.Box([0.006, 0.006, 1.0]), g.MeshLambertMaterial(color=COLOURS["bar"]))
        bar["scaled"]["box"].set_transform(_translation(0, 0, 0.5))
        root["current_scale"].set_object(
            g.Box([0.003, 0.003, BAR_HEIGHT_M]), g.MeshBasicMaterial(color=0xFFFFFF, opacity=0.35, transparent=True)
        )
        root["current_scale"].set_transform(_translation(bar_x + 0.006, 0, geo.face_z_m + BAR_HEIGHT_M / 2))
        force = root["force"]
        force["scaled"]["shaft"].set_object(g.Cylinder(1.0, 0.0012), g.MeshLambertMaterial(color=COLOURS["arrow"]))
        force["scaled"]["shaft"].set_transform(_translation(0, 0, 0.5) @ _Y_TO_Z)
        force["head"]["cone"].set_object(
            g.Cylinder(0.004, radiusTop=0.0, radiusBottom=0.003), g.MeshLambertMaterial(color=COLOURS["arrow"])
        )
        force["head"]["cone"].set_transform(_translation(0, 0, 0.002) @ _Y_TO_Z)
        for hidden in ("/Grid", "/Axes"):
            vis[hidden].set_property("visible", False)
        # meshcat's camera orbits the world origin: put the apparatus's middle there, and look at it
        # from the front from far enough to see it whole, coil top to post foot (y-up camera frame)
        top, bottom = max(geo.coil[2] + geo.coil[1], geo.core[2] + geo.core[1]), geo.post[2] - geo.post[1]
        root.set_transform(_translation(0, 0, -(top + bottom) / 2))
        vis["/Cameras/default/rotated/<object>"].set_property(
            "position", [0.0, 0.0, CAMERA_DISTANCE_PER_M * (top - bottom)]
        )

    def pose(self, gap_m: float, ref_m: float, current_A: float):
        """(ball z, ghost z, bar scale, arrow base z, arrow length) for one instant."""
        geo = self.geometry
        z = float(geo.ball_z_m(gap_m))
        force = float(physics.magnetic_force_N(current_A, gap_m, self.params.km, self.params.min_gap_m))
        bar = max(min(current_A / BAR_FULL_SCALE_A, 1.0), 1e-4) * BAR_HEIGHT_M
        return z, float(geo.ball_z_m(ref_m)), bar, z + geo.ball_radius_m, max(force * ARROW_M_PER_N, 1e-5)

    def apply(self, target, gap_m, ref_m, current_A):
        """Set the moving parts on ``target`` (the visualizer, or an animation frame)."""
        z, ghost, bar, arrow_z, arrow = self.pose(gap_m, ref_m, current_A)
        root = target["maglev"]
        root["ball"].set_transform(_translation(0, 0, z))
        root["ghost"].set_transform(_translation(0, 0, ghost))
        root["force"].set_transform(_translation(0, 0, arrow_z))
        root["force"]["head"].set_transform(_translation(0, 0, arrow))
        if hasattr(target, "current_frame"):  # an animation frame: scale is a property track
            root["current_bar"]["scaled"].set_property("scale", "vector3", [1.0, 1.0, bar])
            root["force"]["scaled"].set_property("scale", "vector3", [1.0, 1.0, arrow])
        else:
            root["current_bar"]["scaled"].set_transform(np.diag([1.0, 1.0, bar, 1.0]))
            root["force"]["scaled"].set_transform(np.diag([1.0, 1.0, arrow, 1.0]))

    def text(self, lines: list[str]) -> None:
        """A panel beside the magnet with ``lines`` (the live view's numbers)."""
        g = self.g
        texture = g.GenericTexture(
            {"type": "_text", "text": " | ".join(lines), "font_size": 20, "font_face": "sans-serif"}
        )
        panel = self.vis["maglev"]["label"]
        panel.set_object(g.Box([0.12, 0.0005, 0.12]), g.MeshBasicMaterial(map=texture, transparent=True))
        panel.set_transform(_translation(0.0, 0.0, self.geometry.face_z_m + 0.05))


def frames(result, fps: int = FPS):
    """Indices of the trace samples shown at ``fps`` (the last sample always included)."""
    step = max(1, int(round(result.config.rate_hz / fps)))
    index = np.arange(0, len(result.trace), step)
    if len(result.trace) and index[-1] != len(result.trace) - 1:
        index = np.append(index, len(result.trace) - 1)
    return index


def build_animation(scene: MaglevScene, result, fps: int = FPS):
    """The recorded run as a meshcat animation: one frame per 1/fps s of simulated time."""
    from meshcat.animation import Animation

    animation = Animation(default_framerate=fps)
    trace = result.trace
    for i in frames(result, fps):
        frame = int(round(trace["time_s"][i] * fps))
        with animation.at_frame(scene.vis, frame) as target:
            scene.apply(target, trace["gap_m"][i], trace["ref_m"][i], trace["current_A"][i])
    return animation


def overlay_data(result, fps: int = FPS) -> dict:
    """Time and numbers per animation frame, for the HTML overlay."""
    index = frames(result, fps)
    t = result.trace
    status = result.outcome.status.value
    return {
        "t": np.round(t["time_s"][index], 4).tolist(),
        "gap_mm": np.round(t["gap_m"][index] * 1e3, 4).tolist(),
        "ref_mm": np.round(t["ref_m"][index] * 1e3, 4).tolist(),
        "current_A": np.round(t["current_A"][index], 4).tolist(),
        "status": status,
        "t_end_s": result.outcome.t_end_s,
        "title": f"{result.controller_label} — {status}",
    }


OVERLAY = """
<div id="maglev-overlay" style="position:absolute;left:12px;top:10px;padding:8px 12px;background:rgba(0,0,0,.55);
 color:#fff;font:14px/1.4 monospace;border-radius:6px;pointer-events:none;z-index:10">loading…</div>
<canvas id="maglev-chart" width="520" height="440" style="position:absolute;right:12px;top:40px;width:34vw;
 max-width:520px;background:rgba(255,255,255,.88);border-radius:6px;pointer-events:none;z-index:10"></canvas>
<script>
(function () {
  var d = __DATA__, windowS = __WINDOW__;
  var box = document.getElementById("maglev-overlay");
  var canvas = document.getElementById("maglev-chart"), ctx = canvas.getContext("2d");
  function range(arrays) {
    var lo = Infinity, hi = -Infinity;
    arrays.forEach(function (a) { a.forEach(function (v) { lo = Math.min(lo, v); hi = Math.max(hi, v); }); });
    var pad = 0.08 * (hi - lo || 1);
    return [lo - pad, hi + pad];
  }
  var gapRange = range([d.gap_mm, d.ref_mm]), currentRange = range([d.current_A]);
  function index(t) {  // the last frame at or before t
    var lo = 0, hi = d.t.length - 1;
    while (lo < hi) { var mid = (lo + hi + 1) >> 1; if (d.t[mid] <= t) lo = mid; else hi = mid - 1; }
    return lo;
  }
  function panel(top, height, series, yr, ylabel, t0, t1, now) {
    var left = 62, right = canvas.width - 14, bottom = top + height;
    ctx.strokeStyle = "#444"; ctx.lineWidth = 1; ctx.strokeRect(left, top, right - left, height);
    ctx.fillStyle = "#222"; ctx.font = "12px sans-serif"; ctx.textAlign = "right";
    for (var k = 0; k <= 4; k++) {
      var v = yr[0] + (yr[1] - yr[0]) * k / 4, tick = bottom - height * k / 4;
      ctx.fillText(v.toFixed(2), left - 4, tick + 4);
    }
    ctx.save(); ctx.translate(14, top + height / 2); ctx.rotate(-Math.PI / 2); ctx.textAlign = "center";
    ctx.fillText(ylabel, 0, 0); ctx.restore();
    function x(t) { return left + (right - left) * (t - t0) / (t1 - t0); }
    function y(v) { return bottom - height * (v - yr[0]) / (yr[1] - yr[0]); }
    var first = index(t0);
    series.forEach(function (s) {
      ctx.strokeStyle = s.colour; ctx.lineWidth = s.width; ctx.setLineDash(s.dash || []); ctx.beginPath();
      for (var i = first; i <= now; i++) {
        var X = x(d.t[i]), Y = y(s.values[i]);
        if (i === first) ctx.moveTo(X, Y); else ctx.lineTo(X, Y);
      }
      ctx.stroke(); ctx.setLineDash([]);
    });
    ctx.strokeStyle = "#c00"; ctx.beginPath();
    ctx.moveTo(x(d.t[now]), top); ctx.lineTo(x(d.t[now]), bottom); ctx.stroke();
    return x;
  }
  function chart(t, now) {
    var t1 = Math.max(t, windowS), t0 = t1 - windowS;
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    ctx.fillStyle = "#222"; ctx.font = "13px sans-serif"; ctx.textAlign = "left";
    ctx.fillText("gap x_b (blue) and reference r (black, dashed)", 62, 16);
    panel(24, 230, [{values: d.ref_mm, colour: "#000", width: 1, dash: [5, 4]},
                    {values: d.gap_mm, colour: "#1f5fbf", width: 2}], gapRange, "gap [mm]", t0, t1, now);
    ctx.fillStyle = "#222"; ctx.textAlign = "left"; ctx.fillText("coil current I (orange)", 62, 282);
    var x = panel(290, 110, [{values: d.current_A, colour: "#e06000", width: 2}], currentRange, "current [A]",
                  t0, t1, now);
    ctx.textAlign = "center";
    for (var k = 0; k <= 6; k++) { var tt = t0 + windowS * k / 6; ctx.fillText(tt.toFixed(1), x(tt), 416); }
    ctx.fillText("time t [s]", canvas.width / 2 + 24, 434);
  }
  function show() {
    var t = (window.viewer && viewer.animator) ? viewer.animator.time : 0;
    var i = index(t);
    box.innerHTML = d.title + "<br>t = " + d.t[i].toFixed(3) + " s<br>gap x_b = " + d.gap_mm[i].toFixed(3) +
      " mm<br>reference r = " + d.ref_mm[i].toFixed(3) + " mm<br>coil current I = " + d.current_A[i].toFixed(3) + " A";
    chart(t, i);
  }
  setInterval(show, 100);
  show();
})();
</script>
"""


def export_html(vis, result) -> str:
    """meshcat's standalone page (viewer, scene and animation inline), with the numbers overlay and
    a strip chart of gap, reference and current over the last ``CHART_WINDOW_S`` of the animation
    clock."""
    html = vis.static_html()
    overlay = OVERLAY.replace("__DATA__", json.dumps(overlay_data(result))).replace("__WINDOW__", f"{CHART_WINDOW_S:g}")
    return html.replace("</body>", overlay + "</body>", 1)


class MeshcatServer:
    """A meshcat server of our own (``maglev.meshcat_server``), bound to ``host`` (loopback by
    default), that ends with this process: stopped and reaped when the block exits (an
    exception, Ctrl-C, or SIGTERM/SIGHUP under ``maglev.processes.signals_end_the_run``), and
    sent SIGTERM by the kernel if this process dies any other way."""

    START_TIMEOUT_S = 20.0

    def __init__(self, host: str = LOOPBACK):
        self.host = host
        self.vis: meshcat.Visualizer | None = None
        self._proc: subprocess.Popen[bytes] | None = None

    def __enter__(self):
        try:
            import meshcat
        except ImportError as error:
            raise ViewerUnavailable(f"meshcat is not installed ({error}): pip install meshcat") from None
        proc = self._proc = subprocess.Popen(
            [sys.executable, "-u", "-m", "maglev.meshcat_server", "--host", self.host],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            bufsize=0,
            preexec_fn=die_with_parent,
            start_new_session=True,
        )
        try:
            urls = self._read_urls(proc)
            with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL; we print it ourselves
                self.vis = meshcat.Visualizer(zmq_url=urls["zmq_url"])
        except BaseException:
            self.stop()
            raise
        return self

    def _read_urls(self, proc: subprocess.Popen[bytes]) -> dict[str, str]:
        stdout, stderr = proc.stdout, proc.stderr
        assert stdout is not None and stderr is not None  # both are pipes
        urls: dict[str, str] = {}
        deadline = time.monotonic() + self.START_TIMEOUT_S
        while len(urls) < 2:
            ready, _, _ = select.select([stdout], [], [], max(0.0, deadline - time.monotonic()))
            line = stdout.readline().decode() if ready else ""  # unbuffered: select sees every byte
            if not line:
                error = stderr.read().decode() if proc.poll() is not None else "no answer"
                raise ViewerUnavailable(f"the meshcat server could not start: {error.strip()[-300:]}")
            key, _, value = line.strip().partition("=")
            if key in ("zmq_url", "web_url"):
                urls[key] = value
        return urls

    @property
    def url(self) -> str:
        if self.vis is None:
            raise RuntimeError("MeshcatServer.url outside its with block")
        return self.vis.url()

    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc else None

    def __exit__(self, *exc):
        self.stop()
        return False

    def stop(self) -> None:
        if self.vis is not None:
            with contextlib.suppress(Exception):
                self.vis.window.zmq_socket.close(linger=0)
            self.vis = None
        proc, self._proc = self._proc, None
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if proc is not None:
            for stream in (proc.stdout, proc.stderr):
                if stream is not None:  # (both are pipes)
                    stream.close()


def play_live(scene: MaglevScene, prepared, progress: bool = True):
    """Run ``prepared`` (a ``sim.runner.PreparedRun``) while drawing it, paced to real time;
    returns the RunResult.

    The loop calls back every 1/FPS s of simulated time; the callback draws the plant's
    state and sleeps until the wall clock has caught up with the simulation.
    """
    from maglev.sim.runner import run

    reference = prepared.reference_m
    every = max(1, int(round(prepared.config.rate_hz / FPS)))
    start = time.perf_counter()

    def draw(plant, k):
        i = min(k, len(reference) - 1)
        scene.apply(scene.vis, plant.gap_m, reference[i], plant.current_A)
        if k % (every * 10) == 0:
            scene.text(
                [
                    f"t = {plant.time_s:.2f} s",
                    f"x = {plant.gap_m * 1e3:.3f} mm",
                    f"r = {reference[i] * 1e3:.3f} mm",
                    f"I = {plant.current_A:.3f} A",
                ]
            )
        delay = plant.time_s - (time.perf_counter() - start)
        if delay > 0:
            time.sleep(delay)

    return run(prepared, progress=False, on_tick=draw, tick_every=every)


def render_png(result, out_dir, fps: int = 10, width: int = 640, height: int = 480) -> int:
    """Frames rendered by MuJoCo's own Renderer (``MUJOCO_GL=egl`` works without a GPU)."""
    import mujoco

    from maglev.outputs import write_bytes_atomic
    from maglev.twin.model import load_model

    model = load_model(**result.config.plant_overrides())
    data = mujoco.MjData(model)
    joint = model.joint(GAP_JOINT)
    count = 0
    import io

    from PIL import Image

    with mujoco.Renderer(model, height, width) as renderer:
        for i in frames(result, fps):
            data.qpos[joint.qposadr[0]] = result.trace["gap_m"][i]
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera="front")
            buffer = io.BytesIO()
            Image.fromarray(renderer.render()).save(buffer, format="png")
            write_bytes_atomic(out_dir / f"frame_{count:05d}.png", buffer.getvalue())
            count += 1
    return count


def loss_note(result) -> str:
    o = result.outcome
    return "" if o.status.ok else f" (the ball was lost: {o.status.value} at {o.t_end_s:.3f} s; shown up to the loss)"


def view_command(
    scenario_name: str,
    overrides: dict,
    live: bool = False,
    html: str | None = None,
    png: str | None = None,
    wait: bool = True,
    out: str | None = None,
    force: bool = False,
    progress: bool = True,
    host: str = LOOPBACK,
) -> int:
    """``maglev view``: simulate a scenario's first run (or replay a run directory) and show it.

    A live view (``live``) and a plain replay are served until Ctrl-C (``wait``); a command that
    asks for files (``html``, ``png``) ends once they are written.  ``png`` alone renders with
    MuJoCo and starts no server.  Returns the exit code."""
    from maglev.outputs import fresh_out_dir, load_run, mark_latest, write_scenario_run
    from maglev.scenarios import registry
    from maglev.sim.runner import prepare, run

    replay = Path(scenario_name)
    if (replay / "metrics.json").exists():
        result, scenario, variant, prepared, out_dir = load_run(replay), None, None, None, None
    else:
        scenario = registry.get(scenario_name)
        (variant, config), *rest = scenario.configs(overrides)
        if rest:
            print(
                f"maglev view: showing the first of {len(rest) + 1} variants ({variant.label}); "
                "choose another with --set",
                file=sys.stderr,
            )
        prepared = prepare(config)  # designs the controller: a bad setting stops here, before any output
        out_dir = fresh_out_dir(f"view-{scenario.name}", out, force)
        result = None
    if host != LOOPBACK:
        print(
            f"maglev view: warning: the viewer listens on {host}: anyone who can reach this machine there can open it",
            file=sys.stderr,
        )
    serve = (live or not (html or png)) and wait

    def keep(result: RunResult) -> None:
        # only a new run is kept (a replay has its result from the start): these are set
        assert scenario is not None and variant is not None and out_dir is not None
        write_scenario_run(scenario, variant, result, scenario.metrics(result), out_dir, single=True, figure=False)
        mark_latest(out_dir)
        print(f"{scenario.title}: {result.outcome.status.value}{loss_note(result)}; results in {out_dir}/")

    with signals_end_the_run():
        if live or html or not png:
            try:
                result = _show(prepared, result, live, html, serve, progress, host, keep)
            except ViewerUnavailable as error:
                if result is None:  # the simulation still runs and its results are kept
                    assert prepared is not None  # (a new run)
                    keep(result := run(prepared, progress=progress))
                print(f"maglev view: error: {error}", file=sys.stderr)
                return 3
        elif result is None:
            assert prepared is not None  # (a new run)
            keep(result := run(prepared, progress=progress))
        if png:
            count = render_png(result, Path(png))
            print(f"{count} frames rendered by MuJoCo into {png}/")
    return 0


def _show(prepared, result, live: bool, html: str | None, serve: bool, progress: bool, host: str, keep):
    """Run (live, or then replay) in a meshcat scene; export ``html``; serve while ``serve``."""
    from maglev.outputs import write_text_atomic
    from maglev.sim.runner import run
    from maglev.twin.model import load_model

    with MeshcatServer(host) as server:
        print(f"meshcat: open {server.url}", flush=True)
        config = result.config if result is not None else prepared.config
        scene = MaglevScene(server.vis, load_model(**config.plant_overrides()))
        if result is None:
            result = play_live(scene, prepared, progress=progress) if live else run(prepared, progress=progress)
            keep(result)
        if html or not live:  # the live scene holds its last frame; a replay and the export need the animation
            server.vis.set_animation(build_animation(scene, result), play=True)
        if html:
            write_text_atomic(Path(html), export_html(server.vis, result))
            print(f"standalone replay written to {html}")
        if serve:
            print("serving; press Ctrl-C to stop", flush=True)
            try:
                while True:
                    time.sleep(0.5)
            except KeyboardInterrupt:
                print("stopped", file=sys.stderr)
    return result

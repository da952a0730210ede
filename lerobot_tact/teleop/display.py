"""The operator display of ``lerobot-tact teleop --display``: a MuJoCo viewer window following the simulation.

A passive viewer (``mujoco.viewer.launch_passive``, mujoco 4.1.0) draws the display copy of the env's model
(:mod:`lerobot_tact.teleop.display_scene`: the box semi-transparent, contact points and forces marked, the
skin cells coloured by touch and proximity) with the env's state copied in after every step, and an overlay
with the episode time, the tracker gate's state, the recording state and the episode count (``set_texts``).

Keys (GLFW key codes; MuJoCo's viewer binds every letter, so the display uses the editing keys):

======== ==================================================================================
Enter    start an episode: reset the scene and record from its first step
End      stop the episode and save it
Delete   discard the episode in progress and reset the scene
Home     reset the scene (while recording: the episode starts again, its frames dropped)
Insert   toggle the skin overlay (coloured cells / the model's plain cells)
======== ==================================================================================

The viewer's own keys and mouse work as usual (Tab shows its panels, Esc a free camera, Backspace resets
only the display's copy). Closing the window ends the teleoperation like Ctrl-C.
"""

from __future__ import annotations

import enum
import os
import queue
import subprocess
import sys
import threading

import numpy as np

from lerobot_tact.errors import TactError


class Command(enum.Enum):
    """What a key asks of the teleoperation loop."""

    START = "start"
    STOP = "stop"
    DISCARD = "discard"
    RESET = "reset"
    TOGGLE_SKIN = "toggle_skin"


KEYS = {257: Command.START, 335: Command.START, 269: Command.STOP, 261: Command.DISCARD}
KEYS |= {268: Command.RESET, 260: Command.TOGGLE_SKIN}
"""GLFW key code -> command: Enter (and keypad Enter) 257/335, End 269, Delete 261, Home 268, Insert 260."""

KEY_HELP = "Enter start | End stop+save | Delete discard | Home reset | Insert skin"
"""The keys, as the overlay and ``--help`` show them."""

NO_DISPLAY_HELP = (
    "--display opens a window and needs a display. On a machine without one, run it in a virtual display: "
    "`xvfb-run -a lerobot-tact teleop --display ...` (apt install xvfb), leaving MUJOCO_GL unset or set to "
    "egl/glfw (MUJOCO_GL=egl or osmesa renders the env's camera headless, but the viewer window always needs "
    "a display); or drop --display."
)

_PROBE = (
    "import glfw, sys\n"
    "if not glfw.init(): sys.exit('glfw.init failed')\n"
    "glfw.window_hint(glfw.VISIBLE, 0)\n"
    "w = glfw.create_window(8, 8, 'probe', None, None)\n"
    "sys.exit(0 if w else 'cannot create a GLFW window with an OpenGL context')\n"
)


def check_display(environ=None, probe: bool = True) -> None:
    """Raise a :class:`TactError` naming ``MUJOCO_GL`` and ``xvfb-run`` when no viewer window can open.

    Args:
        environ: environment to read (default ``os.environ``).
        probe: also open a hidden GLFW window in a subprocess (about 0.3 s; a failing GL driver cannot take
            the caller down, and ``launch_passive`` would wait forever on a window that never opens).
    """
    from lerobot_tact.envs.gl_backend import has_display

    environ = os.environ if environ is None else environ
    if not has_display(environ):
        raise TactError(f"no display (DISPLAY and WAYLAND_DISPLAY are unset). {NO_DISPLAY_HELP}")
    if not probe:
        return
    try:
        r = subprocess.run(
            [sys.executable, "-c", _PROBE], env=dict(environ), capture_output=True, text=True, timeout=60
        )
    except (OSError, subprocess.TimeoutExpired) as e:
        raise TactError(f"cannot open a window ({type(e).__name__}: {e}). {NO_DISPLAY_HELP}") from None
    if r.returncode != 0:
        lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
        why = lines[-1] if lines else f"exit status {r.returncode}"
        shown = environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY")
        raise TactError(f"cannot open a window on display {shown!r} ({why}). {NO_DISPLAY_HELP}")


class LiveDisplay:
    """The viewer window: :meth:`update` after every env step, :meth:`commands` for the keys pressed.

    Args:
        camera: initial free camera (lookat [m], distance [m], azimuth [deg], elevation [deg]): in front of
            the robot and to its left, across the table, so the box, both arms and the chest skin are in view.
    """

    def __init__(self, camera: tuple = ((0.2, 0.0, 0.95), 2.0, 145.0, -25.0)):
        self._keys: queue.SimpleQueue = queue.SimpleQueue()
        self._camera = camera
        self._handle = None
        self._thread: threading.Thread | None = None
        self._source = None
        self.skin_on = True

    def _on_key(self, key: int) -> None:  # viewer thread
        cmd = KEYS.get(int(key))
        if cmd is not None:
            self._keys.put(cmd)

    def _open(self, env) -> None:
        import mujoco
        import mujoco.viewer

        from lerobot_tact.teleop.display_scene import configure_scene

        cam = None
        if self._handle is not None:  # the env loaded a new scene: a new window on the new model
            old = self._handle.cam
            cam = (old.lookat.copy(), old.distance, old.azimuth, old.elevation)
            self.close()
        self._source = env.model
        option = mujoco.MjvOption()
        self._model = configure_scene(env.model, option)
        self._data = mujoco.MjData(self._model)
        mujoco.mj_copyData(self._data, self._model, env.data)
        before = set(threading.enumerate())
        try:
            self._handle = mujoco.viewer.launch_passive(
                self._model, self._data, key_callback=self._on_key, show_left_ui=False, show_right_ui=False
            )
        except Exception as e:  # noqa: BLE001  (GLFW/GL failures come as several types)
            raise TactError(f"cannot open the viewer: {type(e).__name__}: {e}. {NO_DISPLAY_HELP}") from e
        started = [t for t in threading.enumerate() if t not in before]
        self._thread = started[0] if started else None  # the viewer's render thread
        h = self._handle
        with h.lock():
            h.opt.flags[:] = option.flags
            h.opt.sitegroup[:] = option.sitegroup
            h.cam.type = mujoco.mjtCamera.mjCAMERA_FREE
            lookat, dist, az, el = cam or self._camera
            h.cam.lookat[:] = lookat
            h.cam.distance, h.cam.azimuth, h.cam.elevation = dist, az, el
        self._apply_skin_toggle()

    def _apply_skin_toggle(self) -> None:
        with self._handle.lock():
            self._handle.opt.sitegroup[2] = 0 if self.skin_on else 1
            if not self.skin_on:
                self._handle.user_scn.ngeom = 0

    def toggle_skin(self) -> None:
        """Switch between the coloured cells and the model's plain ones."""
        self.skin_on = not self.skin_on
        if self._handle is not None:
            self._apply_skin_toggle()

    def is_running(self) -> bool:
        """False once the window was closed."""
        return self._handle is not None and self._handle.is_running()

    def commands(self) -> list[Command]:
        """The commands of the keys pressed since the last call, in order."""
        out = []
        while True:
            try:
                out.append(self._keys.get_nowait())
            except queue.Empty:
                return out

    def update(self, env, tactile: np.ndarray, overlay: list[tuple[str, str]]) -> None:
        """Show the env's current state.

        Args:
            env: the unwrapped env (``model``, ``data``, ``skin``, ``layout``).
            tactile: its last tactile observation (touch, then proximity).
            overlay: (label, value) rows of the overlay, top to bottom.
        """
        import mujoco

        from lerobot_tact.teleop.display_scene import add_skin_geoms

        if self._handle is None or env.model is not self._source:
            self._open(env)
        h = self._handle
        if not h.is_running():
            return
        with h.lock():
            mujoco.mj_copyData(self._data, self._model, env.data)
            if self.skin_on:
                pos, nrm = env.skin.cell_frames(env.data)
                add_skin_geoms(h.user_scn, pos, nrm, env.layout.pitches, tactile)
        labels = "\n".join(k for k, _ in overlay)
        values = "\n".join(v for _, v in overlay)
        h.set_texts(
            [
                (mujoco.mjtFontScale.mjFONTSCALE_150, mujoco.mjtGridPos.mjGRID_TOPLEFT, labels, values),
                (mujoco.mjtFontScale.mjFONTSCALE_100, mujoco.mjtGridPos.mjGRID_BOTTOMLEFT, "keys", KEY_HELP),
            ]
        )
        h.sync()

    def close(self, timeout: float = 10.0) -> None:
        """Close the window and wait (up to ``timeout`` [s]) for its render thread to end.

        Waiting matters: a process that exits while the render thread still swaps buffers dies of an X error
        (``GLXBadDrawable``) after GLFW was terminated at exit.
        """
        if self._handle is not None:
            self._handle.close()
            self._handle = None
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

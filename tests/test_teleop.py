"""Teleoperation (nasfm.teleop, nasfm.cli.teleop), headless: events are posted by the test.

pygame's dummy video driver needs no display; key presses are posted to its event queue before
the frame they should drive (``event_source``).
"""

from __future__ import annotations

import os

os.environ["SDL_VIDEODRIVER"] = "dummy"
os.environ["SDL_AUDIODRIVER"] = "dummy"

import sys  # noqa: E402

import numba  # noqa: E402
import numpy as np  # noqa: E402
import pygame  # noqa: E402
import pytest  # noqa: E402
import typer  # noqa: E402
from typer.testing import CliRunner  # noqa: E402

from nasfm import teleop as tp  # noqa: E402
from nasfm.cli.teleop import teleop  # noqa: E402
from nasfm.config import SimParams  # noqa: E402
from nasfm.episodes.store import load_episode  # noqa: E402
from nasfm.sim.rollout import Controller, rollout_world  # noqa: E402
from nasfm.sim.state import Outcome, from_specs  # noqa: E402
from nasfm.teleop import view as tv  # noqa: E402
from nasfm.world.spec import parse_env, save_env  # noqa: E402

DT = SimParams().dt  # s, the default time step

A_MAX = SimParams().a_max
SIZE = (320, 240)  # a small window draws fast
STEPS = 90


def env(**kw):
    base = {
        # the drone starts clear of the companion's path, in open space
        "drone": {"position": [-3.0, -3.0, 2.2]},
        "companion": {"position": [0.0, 0.0], "goals": [[12.0, 0.0]]},
    }
    base.update(kw)
    return parse_env(base)


SPEC = env()


def key(kind: int, code: int) -> pygame.event.Event:
    return pygame.event.Event(kind, key=code)


def script(events: dict[int, list[pygame.event.Event]]):
    """An event source: the events to post before each frame."""
    return lambda frame: events.get(frame, [])


def hold(code: int, start: int, stop: int | None = None):
    """Press ``code`` before frame ``start``; release it before frame ``stop``."""
    events = {start: [key(pygame.KEYDOWN, code)]}
    if stop is not None:
        events[stop] = [key(pygame.KEYUP, code)]
    return script(events)


def fly(event_source=None, spec=SPEC, max_steps=STEPS, device="keyboard", out=None):
    return tp.run_teleop(
        spec,
        out,
        device=device,
        realtime=False,
        max_steps=max_steps,
        event_source=event_source,
        size=SIZE,
    )


# ----------------------------------------------------------------------------- keyboard flights


def test_hold_up_then_release_accelerates_forward_then_cruises():
    ep = fly(hold(pygame.K_UP, 0, 30))
    vy = ep.drone_vel[:, 1]
    t = np.arange(ep.frames)
    # +3 m/s² along +y (up the screen) for 30 frames, then nothing: v = a t up to 3 m/s, then held
    np.testing.assert_allclose(vy[:31], A_MAX * t[:31] * DT, atol=1e-12)
    np.testing.assert_allclose(vy[30:], vy[30], atol=1e-12)
    np.testing.assert_allclose(ep.drone_acc[:30], [[0.0, A_MAX, 0.0]] * 30)
    assert not ep.drone_acc[30:].any()
    assert not ep.drone_vel[:, [0, 2]].any()
    assert ep.drone_pos[-1, 1] > ep.drone_pos[0, 1] + 5.0
    assert not ep.contact.any()


@pytest.mark.parametrize(
    ("code", "axis", "sign"),
    [
        (pygame.K_RIGHT, 0, 1),
        (pygame.K_d, 0, 1),
        (pygame.K_LEFT, 0, -1),
        (pygame.K_a, 0, -1),
        (pygame.K_w, 1, 1),
        (pygame.K_DOWN, 1, -1),
        (pygame.K_s, 1, -1),
        (pygame.K_r, 2, 1),
        (pygame.K_PAGEUP, 2, 1),
        (pygame.K_f, 2, -1),
        (pygame.K_PAGEDOWN, 2, -1),
    ],
)
def test_each_key_accelerates_along_its_axis(code, axis, sign):
    ep = fly(hold(code, 0, 10), max_steps=12)
    expected = np.zeros(3)
    expected[axis] = sign * A_MAX
    np.testing.assert_allclose(ep.drone_acc[:10], [expected] * 10)
    np.testing.assert_allclose(ep.drone_vel[10], expected * 10 * DT)
    moved = ep.drone_pos[-1] - ep.drone_pos[0]
    assert sign * moved[axis] > 0.1
    assert not np.delete(moved, axis).any()


def test_holding_the_up_key_climbs():
    ep = fly(hold(pygame.K_r, 0))
    z = ep.drone_pos[:, 2]
    assert np.all(np.diff(z) > 0)
    assert z[-1] > z[0] + 2.0


def test_no_input_holds_the_initial_velocity():
    spec = env(drone={"position": [-3.0, -3.0, 2.2], "velocity": [0.5, -0.2, 0.1]})
    ep = fly(None, spec)
    assert ep.frames == STEPS + 1
    assert not ep.drone_acc.any()
    np.testing.assert_array_equal(ep.drone_vel, np.tile([0.5, -0.2, 0.1], (ep.frames, 1)))


def test_space_brakes_to_a_stop_and_stays_stopped():
    brake = [key(pygame.KEYUP, pygame.K_UP), key(pygame.KEYDOWN, pygame.K_SPACE)]
    ep = fly(script({0: [key(pygame.KEYDOWN, pygame.K_UP)], 15: brake}))
    speed = np.linalg.norm(ep.drone_vel, axis=1)
    assert speed[15] == pytest.approx(1.5)
    assert np.all(np.diff(speed[15:]) <= 1e-12)
    # 1.5 m/s at 3 m/s² stops in 0.5 s = 15 frames, and never reverses
    assert speed[30] == pytest.approx(0.0, abs=1e-12)
    assert not ep.drone_vel[31:].any()
    assert np.abs(ep.drone_acc).max() <= A_MAX + 1e-9  # (recorded as applied, rounded)
    assert np.all(ep.drone_acc[15:30, 1] < 0)


@pytest.mark.parametrize(
    "stop",
    [
        key(pygame.KEYDOWN, pygame.K_ESCAPE),
        key(pygame.KEYDOWN, pygame.K_q),
        pygame.event.Event(pygame.QUIT),
    ],
)
def test_escape_ends_the_episode_early(stop, tmp_path):
    out = tmp_path / "ep.parquet"
    ep = fly(script({0: [key(pygame.KEYDOWN, pygame.K_UP)], 10: [stop]}), out=out)
    assert ep.frames == 11 < STEPS
    assert ep.outcome == Outcome.RUNNING
    assert not ep.drone_acc[-1].any()  # the last frame commands nothing
    assert out.exists()


def test_the_saved_episode_loads_back(tmp_path):
    out = tmp_path / "flights" / "ep.parquet"
    ep = fly(hold(pygame.K_RIGHT, 0, 20), out=out)
    back = load_episode(out)
    assert back.controller == "teleop"
    assert back.frames == ep.frames
    for name in ("drone_pos", "drone_vel", "drone_acc", "people_pos", "people_vel", "contact"):
        np.testing.assert_array_equal(getattr(back, name), getattr(ep, name))
    assert [p.name for p in out.parent.iterdir()] == ["ep.parquet"]  # no temporary file left


def test_recorded_like_any_rollout():
    class Zero:
        name = "teleop"

        def reset(self, world):
            pass

        def act(self, world):
            return np.zeros((1, 3))

    spec = env(bots=[{"start": [5.0, -3.0], "goal": [5.0, 3.0]}])
    threads = numba.get_num_threads()
    numba.set_num_threads(1)  # one environment: the pool's wake-ups would only slow it down
    try:
        (ref,) = rollout_world(from_specs([spec]), [spec], Zero(), max_steps=STEPS)
    finally:
        numba.set_num_threads(threads)
    ep = fly(None, spec)
    assert ep.outcome == ref.outcome and ep.frames == ref.frames
    for name in ("drone_pos", "drone_vel", "drone_acc", "people_pos", "people_vel", "contact"):
        np.testing.assert_array_equal(getattr(ep, name), getattr(ref, name))


def test_episode_ends_with_the_environment():
    ep = fly(None, env(time_limit=1.0), max_steps=None)
    assert ep.frames == 31
    assert ep.outcome == Outcome.TIMEOUT


# ----------------------------------------------------------------------------- devices


def test_keyboard_device_tracks_keys_from_events():
    dev = tp.KeyboardDevice()
    dev.handle(key(pygame.KEYDOWN, pygame.K_UP))
    dev.handle(key(pygame.KEYDOWN, pygame.K_w))  # the same axis twice: still full, not double
    dev.handle(key(pygame.KEYDOWN, pygame.K_LEFT))
    dev.handle(key(pygame.KEYDOWN, pygame.K_RIGHT))  # opposite keys cancel
    assert dev.command() == tp.Command((0.0, 1.0, 0.0))
    dev.handle(key(pygame.KEYUP, pygame.K_UP))
    assert dev.command().axes == (0.0, 1.0, 0.0)
    dev.handle(key(pygame.KEYUP, pygame.K_w))
    dev.handle(key(pygame.KEYUP, pygame.K_PAGEUP))  # released without a press: ignored
    dev.handle(key(pygame.KEYDOWN, pygame.K_SPACE))
    assert dev.command() == tp.Command((0.0, 0.0, 0.0), brake=True)
    dev.handle(pygame.event.Event(pygame.WINDOWFOCUSLOST))
    assert dev.command() == tp.Command() and not dev.held
    assert not dev.quit_requested


def test_deadzone_mapping():
    dz = 0.2
    assert not tp.apply_deadzone((0.15, -0.1), dz).any()
    assert not tp.apply_deadzone((0.2, 0.0), dz).any()
    # linear from the zone's edge (0) to full deflection (1), direction kept
    np.testing.assert_allclose(tp.apply_deadzone((0.6, 0.0), dz), (0.5, 0.0))
    np.testing.assert_allclose(tp.apply_deadzone((0.0, -1.0), dz), (0.0, -1.0))
    v = tp.apply_deadzone((0.36, 0.48), dz)  # length 0.6
    np.testing.assert_allclose(v, np.array([0.6, 0.8]) * 0.5)
    # a square gate's corner is capped at length 1
    np.testing.assert_allclose(np.linalg.norm(tp.apply_deadzone((1.0, 1.0), dz)), 1.0)
    np.testing.assert_allclose(tp.apply_deadzone((-0.6,), dz), (-0.5,))
    np.testing.assert_allclose(tp.apply_deadzone((0.3,), 0.0), (0.3,))  # no zone: identity


def test_gamepad_axes_follow_world_frame():
    pad = tp.GamepadDevice(tp.GamepadParams(deadzone=0.1))
    # SDL's vertical axes grow downward: stick forward (-1) means +y / climb
    np.testing.assert_allclose(pad.axes_from_raw(0.0, -1.0, 0.0), (0.0, 1.0, 0.0))
    np.testing.assert_allclose(pad.axes_from_raw(1.0, 0.0, 1.0), (1.0, 0.0, -1.0))
    np.testing.assert_allclose(pad.axes_from_raw(0.05, -0.05, 0.09), (0.0, 0.0, 0.0))
    np.testing.assert_allclose(pad.axes_from_raw(0.55, 0.0, -0.55), (0.5, 0.0, 0.5))


def test_gamepad_device_from_joystick_events():
    pad = tp.GamepadDevice(tp.GamepadParams(z_axis=3), instance_id=7)

    def axis(a, value, joy=7):
        return pygame.event.Event(pygame.JOYAXISMOTION, instance_id=joy, axis=a, value=value)

    pad.handle(axis(1, -1.0))
    pad.handle(axis(3, -1.0))
    pad.handle(axis(0, 1.0, joy=8))  # another pad: ignored
    assert pad.command() == tp.Command((0.0, 1.0, 1.0))
    pad.handle(pygame.event.Event(pygame.JOYBUTTONDOWN, instance_id=7, button=0))
    assert pad.command().brake
    pad.handle(pygame.event.Event(pygame.JOYBUTTONUP, instance_id=7, button=0))
    assert not pad.command().brake
    pad.handle(key(pygame.KEYDOWN, pygame.K_RIGHT))  # the keyboard works too
    assert pad.command().axes == (1.0, 1.0, 1.0)
    pad.handle(pygame.event.Event(pygame.JOYDEVICEREMOVED, instance_id=7))
    assert pad.command().brake  # unplugged: brake
    pad.handle(key(pygame.KEYDOWN, pygame.K_ESCAPE))
    assert pad.quit_requested


def test_gamepad_flight_with_posted_events():
    stick = pygame.event.Event(pygame.JOYAXISMOTION, instance_id=0, axis=0, value=-1.0)
    ep = fly(script({0: [stick]}), max_steps=10, device=tp.GamepadDevice())
    np.testing.assert_allclose(ep.drone_acc[:10], [[-A_MAX, 0.0, 0.0]] * 10)


def test_no_gamepad_is_a_clear_error():
    with pytest.raises(ValueError, match="no game pad"):
        fly(None, device="gamepad")
    with pytest.raises(ValueError, match="choose one of keyboard, gamepad"):
        fly(None, device="mouse")


def test_controller_flies_one_environment():
    ctrl = tp.TeleopController(tp.KeyboardDevice())
    assert isinstance(ctrl, Controller) and ctrl.name == "teleop"
    with pytest.raises(ValueError, match="one environment"):
        ctrl.reset(from_specs([SPEC, SPEC]))


# ----------------------------------------------------------------------------- view


def _view(spec):
    pygame.display.init()
    return tp.TeleopView(spec, size=(640, 480), surface=pygame.Surface((640, 480)))


def _colour(view, xy):
    return tuple(view.surface.get_at(view.to_screen(xy)))[:3]


def test_view_draws_the_prediction_one_second_ahead():
    spec = env(
        walls=[{"center": [2.0, 2.0, 1.0], "size": [2.0, 0.4, 2.0], "yaw": 0.5}],
        trunks=[{"center": [-2.0, 2.0], "radius": 0.4, "height": 4.0}],
    )
    world = from_specs([spec])
    world = world.replace(people_vel=np.array([[[0.8, 0.6]]]))
    view = _view(spec)
    try:
        view.draw(world)
        # camera centred between companion and drone
        assert view.to_screen((-1.5, -1.5)) == (275, 240)
        assert _colour(view, (0.8, 0.6)) == tv._PREDICTION
        assert _colour(view, (0.0, 0.0)) == tv._COMPANION
        assert _colour(view, (-2.0, 2.0)) == tv._TRUNK  # reaches the drone's height
        corner = (2.0 + 0.9 * np.cos(0.5), 2.0 + 0.9 * np.sin(0.5))  # along the rotated wall
        assert _colour(view, corner) == tv._BLOCK
        assert _colour(view, (2.0, 2.0 + 1.0)) != tv._BLOCK
    finally:
        pygame.quit()


@pytest.mark.parametrize("hidden", [False, True])
def test_view_hides_goals_when_asked(hidden):
    spec = env(companion={"position": [0.0, 0.0], "goals": [[3.0, 1.0]], "goals_hidden": hidden})
    view = _view(spec)
    try:
        view.draw(from_specs([spec]))
        assert (_colour(view, (3.0, 1.0)) == tv._GOAL) is not hidden
    finally:
        pygame.quit()


def test_screenshot_of_the_live_window(tmp_path):
    shot = tmp_path / "view.png"

    def source(frame):
        if frame == 20:
            pygame.image.save(pygame.display.get_surface(), str(shot))
        return [key(pygame.KEYDOWN, pygame.K_UP)] if frame == 0 else []

    fly(source, max_steps=25)
    assert shot.read_bytes().startswith(b"\x89PNG")


# ----------------------------------------------------------------------------- CLI


@pytest.fixture
def app() -> typer.Typer:
    app = typer.Typer()
    app.command("teleop")(teleop)
    return app


def test_cli_records_an_episode(tmp_path, app):
    env_file = tmp_path / "env.yaml"
    save_env(SPEC, env_file)
    out = tmp_path / "ep.parquet"
    result = CliRunner().invoke(app, [str(env_file), "--out", str(out), "--max-steps", "5"])
    assert result.exit_code == 0, result.output
    assert "space" in result.stdout and "Esc" in result.stdout  # the keys are explained
    assert "teleop" in result.stdout
    assert load_episode(out).frames == 6


def test_cli_bad_env_file(tmp_path, app):
    bad = tmp_path / "bad.yaml"
    bad.write_text("drone: {position: [0, 0]}\n")
    result = CliRunner().invoke(app, [str(bad), "--out", str(tmp_path / "ep.parquet")])
    assert result.exit_code == 1
    assert result.stderr.count("\n") == 1 and str(bad) in result.stderr
    assert not (tmp_path / "ep.parquet").exists()


def test_cli_unknown_device(tmp_path, app):
    env_file = tmp_path / "env.yaml"
    save_env(SPEC, env_file)
    args = [str(env_file), "--out", str(tmp_path / "ep.parquet"), "--device", "mouse"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 1
    assert result.stderr == "error: unknown input device 'mouse': choose one of keyboard, gamepad\n"


def test_cli_without_pygame(tmp_path, app, monkeypatch):
    env_file = tmp_path / "env.yaml"
    save_env(SPEC, env_file)
    monkeypatch.setitem(sys.modules, "pygame", None)  # import pygame now fails
    for name in [m for m in sys.modules if m == "nasfm.teleop" or m.startswith("nasfm.teleop.")]:
        monkeypatch.delitem(sys.modules, name)
    result = CliRunner().invoke(app, [str(env_file), "--out", str(tmp_path / "ep.parquet")])
    assert result.exit_code == 1
    assert result.stderr.count("\n") == 1
    assert "pip install 'nasfm[teleop]'" in result.stderr


def test_view_explains_its_marks_and_shows_a_scale():
    spec = env(companion={"position": [0.0, 0.0], "goals": [[30.0, 1.0]]})
    view = _view(spec)
    try:
        view.draw(from_specs([spec]))
        texts = " ".join(text for _, text in view.LEGEND)
        assert "green ring: zone B" in texts and "red ring: zone C" in texts
        assert "red dot: companion in 1 s" in texts
        assert tuple(view.surface.get_at((12, view.map_size[1] - 34)))[:3] == tv._INK  # scale
        # the goal lies off screen: the dashed line toward it reaches the map's edge
        edge = [tuple(view.surface.get_at((x, y)))[:3] for x in range(view.map_size[0] - 3,
                view.map_size[0]) for y in range(view.map_size[1])]  # fmt: skip
        assert tv._GOAL in edge
    finally:
        pygame.quit()

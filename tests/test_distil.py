"""The zeroth-order teacher and the ``distil`` phases that regress the ODE onto its trajectory (ode.distil)."""

from __future__ import annotations

import dataclasses
import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import COPPER, RUSTING_STEEL, tiny_rgb_config, tiny_svbrdf_config

from ndae.ode.checkpoint import load_config
from ndae.ode.config import LOSS_WEIGHTS, ConfigError, PhaseConfig, TrainConfig, preset
from ndae.ode.distil import TEACHER, Teacher, teacher_clock
from ndae.ode.losses import distil
from ndae.ode.projection import Model, make_variant
from ndae.ode.sample import load_run
from ndae.ode.train import train


def test_the_distil_loss_compares_the_channels_with_a_meaning_only():
    z = jax.random.normal(jax.random.PRNGKey(0), (8, 8, 18))
    assert float(distil(z, z[..., :9])) == 0.0
    assert float(distil(z, z[..., :9] + 0.1)) == pytest.approx(0.01, rel=1e-4)
    free = z.at[..., 9:].add(5.0)  # the free channels are the ODE's own
    assert float(distil(free, z[..., :9] + 0.1)) == pytest.approx(0.01, rel=1e-4)
    for kind, shown in (("svbrdf", 9), ("rgb", 3)):
        cfg = preset(kind, "quick")
        v = make_variant(cfg, None)
        model = v.init_model(cfg.unet, jax.random.PRNGKey(1))
        target = z[..., :shown] - 0.2
        assert float(v.loss("distil", model, z, target, jax.random.PRNGKey(2))) == pytest.approx(0.04, rel=1e-4)


def test_a_gradient_weight_weighs_the_distribution_of_the_teachers_detail_wherever_it_lies():
    """Beside the values' squared error, the SWD of the forward differences at that weight: nothing for an offset or
    a shift (the same detail, moved), something for a smoothed state (the detail a regression averages away)."""
    key = jax.random.PRNGKey(3)
    z = jax.random.normal(jax.random.PRNGKey(0), (32, 32, 12))
    target = z[..., :9]
    assert float(distil(z, target + 0.1, 10.0, key)) == pytest.approx(0.01, rel=1e-4)
    shifted = jnp.roll(z, 5, axis=1)
    assert float(distil(shifted, target)) > 1.0
    assert float(distil(shifted, target, 10.0, key)) == pytest.approx(float(distil(shifted, target)), rel=1e-5)
    smooth = z.at[..., :9].set(0.5 * (target + jnp.roll(target, 1, axis=1)))
    term = float(distil(smooth, target, 10.0, key)) - float(distil(smooth, target))
    assert term > 0.5 * float(distil(smooth, target))
    for kind, shown in (("svbrdf", 9), ("rgb", 3)):
        cfg = dataclasses.replace(preset(kind, "quick"), gradient_weight=10.0)
        cfg.check()
        assert cfg.teacher_config() == preset(kind, "quick").teacher_config()  # the teacher learns the frames
        v = make_variant(cfg, None)
        model = v.init_model(cfg.unet, jax.random.PRNGKey(1))
        got = v.loss("distil", model, smooth, target[..., :shown], key)
        assert float(got) == pytest.approx(float(distil(smooth, target[..., :shown], 10.0, key)), rel=1e-5)
    with pytest.raises(ConfigError, match="gradient_weight"):
        dataclasses.replace(preset("rgb", "quick"), gradient_weight=-1.0).check()


def _assert_same_settings(a, b, ignored: set[str]) -> None:
    """Every config field but the ``ignored`` ones is the same in ``a`` and ``b``."""
    for f in dataclasses.fields(a):
        if f.name not in ignored:
            assert getattr(a, f.name) == getattr(b, f.name), f.name


def test_the_quick_svbrdf_teacher_trains_what_the_direct_preset_does():
    """The teacher of the svBRDF quick preset is a `direct` preset's run with a shorter whole-frame phase: every
    setting that changes what is trained is the same, phase by phase, but the phases' lengths (and the name and the
    checkpoint interval)."""
    teacher, direct = preset("svbrdf", "quick").teacher_config(), preset("svbrdf", "direct")
    assert teacher.order == 0 and not teacher.teacher_phases
    assert [p.iters for p in teacher.phases] == [120, 4680, 600]  # (the direct preset's lengths: test_supplement)
    assert [dataclasses.replace(p, iters=0) for p in teacher.phases] == [
        dataclasses.replace(p, iters=0) for p in direct.phases
    ]
    _assert_same_settings(teacher, direct, ignored={"preset", "checkpoint_every", "phases", *LOSS_WEIGHTS})
    for a, b in zip(teacher.phases, direct.phases):
        assert [getattr(teacher.at_phase(a), n) for n in LOSS_WEIGHTS] == [
            getattr(direct.at_phase(b), n) for n in LOSS_WEIGHTS
        ]
    quick = preset("svbrdf", "quick")
    assert [p.loss for p in quick.phases] == ["distil"] and quick.order == 1
    # the ODE half as wide again as its teacher (the direct preset's network), the rest of its network the same
    assert quick.unet == dataclasses.replace(direct.unet, widths=(24, 48)) and quick.teacher_widths == (16, 32)


def test_the_quick_rgb_preset_distils_the_direct_preset_then_sharpens_on_the_frames():
    """The RGB quick preset's teacher is the `direct` preset's run on the quick preset's clock; the ODE keeps the
    noise in its hidden channels at t_S (the seeds of the teacher's forms), regresses onto the teacher, then trains on
    the frames from a fresh optimiser state at a lower rate, anchored to the teacher's states."""
    quick, direct = preset("rgb", "quick"), preset("rgb", "direct")
    teacher = quick.teacher_config()
    assert teacher.order == 0 and teacher.phases == direct.phases and not teacher.teacher_phases
    # the warm-up is the ODE's; the clock is quick's
    _assert_same_settings(teacher, direct, ignored={"preset", "checkpoint_every", "warmup", "retime"})
    assert teacher.retime == quick.retime == 0.5 and direct.retime == 0.0
    assert quick.order == 1 and quick.warmup == "seeded" and direct.warmup == "direct"
    distil_phase, frames = quick.phases
    assert (distil_phase.loss, distil_phase.refresh, distil_phase.lr) == ("distil", 11, 1e-3)
    assert (frames.loss, frames.fresh_optimizer, frames.lr, frames.anchor) == ("global", True, 1e-4, 0.1)
    assert distil_phase.anchor == 0.0
    assert frames.lr < quick.lr_min < distil_phase.lr  # below the floor: the plateau schedule leaves it there
    assert quick.iters == 2800 and sum(p.iters for p in quick.teacher_phases) == 5400


def test_a_phase_sets_its_own_texture_distance():
    """A phase's ``distance`` replaces the config's for that phase only (the variant it trains with compares with it);
    an unknown name is refused with the phase and the names there are."""
    from ndae.ode.features import random_multiscale

    quick = preset("rgb", "quick")
    cfg = dataclasses.replace(quick, phases=(quick.phases[0], dataclasses.replace(quick.phases[1], distance="gram")))
    cfg.check()
    assert [cfg.at_phase(p).distance for p in cfg.phases] == ["swd", "gram"]
    assert make_variant(cfg.at_phase(cfg.phases[1]), random_multiscale()).distance == "gram"
    assert TrainConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg  # config.json keeps it
    bad = dataclasses.replace(cfg, phases=(cfg.phases[0], dataclasses.replace(cfg.phases[1], distance="nope")))
    with pytest.raises(
        ConfigError, match=r"field 'phases\[1\]\.distance' must be one of swd, gram, swd_quadrants, got 'nope'"
    ):
        bad.check()


@pytest.mark.parametrize("kind", ["rgb", "svbrdf"])
def test_a_kinetic_penalty_weighs_the_ode_and_leaves_its_teacher_as_it_was(kind):
    """``kinetic`` on a distilled preset: the ODE keeps it, the zeroth-order teacher (which order 0 refuses it for)
    is the same run as without it, so ``--set kinetic=...`` trains, and a finished teacher serves both."""
    cfg = dataclasses.replace(preset(kind, "quick"), kinetic=0.1)
    cfg.check()
    teacher = cfg.teacher_config()
    teacher.check()
    assert cfg.kinetic == 0.1 and teacher.kinetic == 0.0
    assert teacher == preset(kind, "quick").teacher_config()
    with pytest.raises(ConfigError, match="field 'kinetic' must be 0 for order 0"):
        dataclasses.replace(teacher, kinetic=0.1).check()


def test_the_teacher_follows_iters_and_size():
    from ndae.ode.config import configured

    quick = preset("svbrdf", "quick")
    short = quick.with_iters(quick.iters // 10)
    assert short.iters == quick.iters // 10
    assert sum(p.iters for p in short.teacher_phases) == round(sum(p.iters for p in quick.teacher_phases) / 10)
    tiny = quick.with_iters(1)
    assert [p.iters for p in tiny.teacher_phases] == [1, 1, 1] and tiny.iters == 1  # each teacher phase keeps one
    small = configured("svbrdf", "quick", size=16)
    assert small.crop == 8 and [p.crop for p in small.teacher_phases] == [0, 0, 16]  # the whole frame stays whole
    small.check()


def test_a_distil_schedule_needs_its_teacher_and_the_ode():
    quick = preset("svbrdf", "quick")
    with pytest.raises(ConfigError, match="'distil' phases and 'teacher_phases' go together"):
        dataclasses.replace(quick, teacher_phases=()).check()
    with pytest.raises(ConfigError, match="'distil' phases and 'teacher_phases' go together"):
        dataclasses.replace(preset("svbrdf", "direct"), teacher_phases=quick.teacher_phases, order=1).check()
    with pytest.raises(ConfigError, match="use --preset direct"):
        dataclasses.replace(quick, order=0).check()
    with pytest.raises(ConfigError, match="must not hold a 'distil' phase"):
        dataclasses.replace(quick, teacher_phases=quick.phases).check()
    # the teacher's own config is checked too
    bad = (PhaseConfig("local", 10, 6, crop=128),)
    with pytest.raises(ConfigError, match="crop size 128 must be .* at most the frame size 64"):
        dataclasses.replace(quick, teacher_phases=bad).check()


def test_a_teacher_of_its_own_width_trains_beside_the_ode(tmp_path):
    """``teacher_widths``: the teacher's network has those widths and the ODE keeps its own, each saved so in its
    config and checkpoint; the ODE's targets are that teacher's states."""
    cfg = dataclasses.replace(_distil_config(), teacher_widths=(4, 8))
    cfg.check()
    assert cfg.teacher_config().unet == dataclasses.replace(cfg.unet, widths=(4, 8))
    assert not cfg.teacher_config().teacher_widths
    train(COPPER, tmp_path, cfg, progress=False)
    ode, teacher = load_run(tmp_path), load_run(tmp_path / TEACHER)
    assert ode.config.unet.widths == (8, 16) and teacher.config.unet.widths == (4, 8)
    assert ode.config.teacher_widths == (4, 8) and ode.config.unet.channels == teacher.config.unet.channels
    params = [sum(x.size for x in jax.tree.leaves(eqx.filter(r.model, eqx.is_array))) for r in (ode, teacher)]
    assert params[1] < params[0] / 3  # half the widths: about a quarter of the convolutions' weights
    log = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert log[0]["loss"] == pytest.approx(_iteration_zero_loss(ode, teacher), rel=1e-4)  # the narrow one's states


def test_teacher_widths_need_a_teacher_and_positive_widths():
    quick = preset("svbrdf", "quick")
    with pytest.raises(ConfigError, match="field 'teacher_widths' is set but the run has no 'teacher_phases'"):
        dataclasses.replace(preset("svbrdf", "direct"), teacher_widths=(8, 16)).check()
    with pytest.raises(ConfigError, match=r"field 'teacher_widths' must list positive widths, got \[16, 0\]"):
        dataclasses.replace(quick, teacher_widths=(16, 0)).check()
    assert TrainConfig.from_dict({**quick.to_dict(), "teacher_widths": [8, 16]}).teacher_widths == (8, 16)
    older = {k: v for k, v in quick.to_dict().items() if k != "teacher_widths"}  # a run saved before the field
    assert TrainConfig.from_dict(older).teacher_config().unet.widths == quick.unet.widths


def _distil_config():
    return tiny_svbrdf_config(
        teacher_phases=(PhaseConfig("init", 3, 1, lr=1e-2), PhaseConfig("local", 4, 3, fresh_optimizer=True, lr=2e-3)),
        phases=(PhaseConfig("distil", 16, 4, lr=1e-2),),
        eval_every=8,
        checkpoint_every=4,
    )


@pytest.fixture(scope="module")
def distilled(tmp_path_factory):
    """A tiny distilled run trained straight, and the same run stopped inside the teacher, then inside a refresh
    cycle of the ODE, and resumed twice."""
    root = tmp_path_factory.mktemp("distil")
    cfg = _distil_config()
    straight = train(COPPER, root / "straight", cfg, progress=False)
    first = train(COPPER, root / "resumed", cfg, progress=False, time_budget=-1)  # out of time after one iteration
    second = train(COPPER, root / "resumed", cfg, progress=False, resume=True, stop_after=6)  # k = 2 of 4
    third = train(COPPER, root / "resumed", cfg, progress=False, resume=True)
    return root, cfg, (straight, first, second, third)


def _same_run(straight, resumed) -> list[dict]:
    """Assert that two run folders hold the same ODE and teacher checkpoints, byte for byte, and the same log up to
    the iterations' timings; return the straight run's log."""
    for name in ("checkpoint.ndae", f"{TEACHER}/checkpoint.ndae"):
        assert (straight / name).read_bytes() == (resumed / name).read_bytes(), name
    logs = [[json.loads(line) for line in (r / "log.jsonl").read_text().splitlines()] for r in (straight, resumed)]
    assert logs[0] == [dict(r, seconds=s["seconds"]) for r, s in zip(logs[1], logs[0])]
    return logs[0]


def test_a_distilled_run_trains_its_teacher_first_and_resumes_exactly(distilled):
    root, cfg, (straight, first, second, third) = distilled
    assert first["teacher"]["iters_done"] == 1 and first["iters_done"] == 0  # the ODE waits for its teacher
    assert second["teacher"]["iters_done"] == 7 and second["iters_done"] == 6 and third["iters_done"] == 16
    for run in ("straight", "resumed"):
        teacher_cfg, _ = load_config(root / run / TEACHER)
        assert teacher_cfg.order == 0 and teacher_cfg.phases == cfg.teacher_phases and not teacher_cfg.teacher_phases
    log = _same_run(root / "straight", root / "resumed")
    assert len(log) == 16
    assert {r["phase"] for r in log} == {"distil"} and straight["final_loss"] == third["final_loss"]


def test_distil_targets_are_the_teachers_states_for_the_cycles_noise(distilled):
    """Iteration 0 recomputed by hand (``_iteration_zero_loss``); after training the ODE is closer to the teacher
    on noise it never saw, and renders with the teacher's flash."""
    root, cfg, _ = distilled
    run, teacher = load_run(root / "straight"), load_run(root / "straight" / TEACHER)
    log = [json.loads(line) for line in (root / "straight" / "log.jsonl").read_text().splitlines()]
    assert log[0]["t1"] == cfg.t_start and log[0]["loss"] == pytest.approx(_iteration_zero_loss(run, teacher), rel=1e-4)
    assert float(run.model.extra["log_intensity"]) == float(teacher.model.extra["log_intensity"])

    variant, shown = run.variant, run.variant.shown_channels(cfg)
    start = variant.init_model(cfg.unet, jax.random.PRNGKey(cfg.seed))
    other = variant.noise(jax.random.PRNGKey(99), cfg.crop, 18)
    ts = jnp.linspace(cfg.t_start, cfg.t_end, 5)

    def gap(model):
        from ndae.ode.dynamics import make_dynamics

        zs, _, ok = make_dynamics(cfg).trajectory(model, other, cfg.t_warmup, ts, 256)
        wanted = jax.vmap(lambda t: teacher.model(t, other))(ts)[..., :shown]
        return float(np.mean(np.square(np.asarray(zs[..., :shown]) - np.asarray(wanted))))

    assert gap(run.model) < 0.8 * gap(start)


def _iteration_zero_loss(run, teacher) -> float:
    """A distilled svBRDF run's first loss by hand: the cycle's noise from the iteration's key, the ODE's one-pass
    first frame from the initial field (warmup "direct": the network's output at t_I), against the teacher's state
    at t_S for the same noise."""
    cfg, variant = run.config, run.variant
    start = variant.init_model(cfg.unet, jax.random.PRNGKey(cfg.seed))
    key = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(cfg.seed), 0), 3)[0]
    noise = variant.noise(key, cfg.crop, cfg.unet.channels)
    target = teacher.model(jnp.float32(cfg.t_start), noise)[..., : variant.shown_channels(cfg)]
    return float(distil(start(jnp.float32(cfg.t_warmup), noise), target))


def test_frames_after_distillation_start_afresh_and_resume_exactly(tmp_path):
    """A teacher, a regression onto it, then the frames' loss from a fresh Adam state at its own learning rate (the
    schedule tried for RGB long, README): a run stopped at that boundary resumes into the same run."""
    cfg = tiny_rgb_config(
        teacher_phases=(PhaseConfig("global", 4, 1, lr=1e-2),),
        phases=(PhaseConfig("distil", 6, 3, lr=1e-2), PhaseConfig("global", 6, 3, fresh_optimizer=True, lr=2e-3)),
        warmup="seeded",
        eval_every=3,
        checkpoint_every=3,
    )
    cfg.check()
    straight = train(RUSTING_STEEL, tmp_path / "straight", cfg, progress=False)
    assert train(RUSTING_STEEL, tmp_path / "resumed", cfg, progress=False, stop_after=6)["iters_done"] == 6
    resumed = train(RUSTING_STEEL, tmp_path / "resumed", cfg, progress=False, resume=True)
    assert straight["iters_done"] == resumed["iters_done"] == 12 and straight["final_loss"] == resumed["final_loss"]
    log = _same_run(tmp_path / "straight", tmp_path / "resumed")
    assert [r["phase"] for r in log] == ["distil"] * 6 + ["global"] * 6
    assert log[5]["lr"] == 1e-2 and log[6]["lr"] == 2e-3  # the frames' phase starts at its own rate
    assert {r["iter"] for r in log if "eval_loss" in r} == {2, 5, 8, 11}


def _anchored_config(anchor: float):
    """A teacher, a regression onto it, then two cycles on the frames anchored to the teacher at ``anchor``."""
    return tiny_rgb_config(
        teacher_phases=(PhaseConfig("global", 4, 1, lr=1e-2),),
        phases=(
            PhaseConfig("distil", 6, 3, lr=1e-2),
            PhaseConfig("global", 6, 3, fresh_optimizer=True, lr=2e-3, anchor=anchor),
        ),
        warmup="seeded",
        eval_every=3,
        checkpoint_every=3,
    )


def test_an_anchored_frame_phase_adds_the_teachers_state_as_a_second_target(tmp_path):
    """The first anchored iteration starts from the same model and state whatever the weight, so its loss is the
    frames' loss plus the weight times the distil loss onto the teacher's state: linear in the weight, and more than
    the frames' alone. A run stopped inside an anchored cycle resumes into the same run."""
    logs, results = {}, {}
    for name, anchor, stop in (("free", 0.0, 7), ("one", 1.0, None), ("two", 2.0, 7), ("resumed", 1.0, 8)):
        cfg = _anchored_config(anchor)
        cfg.check()
        results[name] = train(RUSTING_STEEL, tmp_path / name, cfg, progress=False, stop_after=stop)
        logs[name] = [json.loads(line) for line in (tmp_path / name / "log.jsonl").read_text().splitlines()]
    assert [r["loss"] for r in logs["one"][:6]] == [r["loss"] for r in logs["free"][:6]]  # the regression is the same
    first = {name: logs[name][6]["loss"] for name in ("free", "one", "two")}
    assert logs["one"][6]["phase"] == "global" and first["one"] > first["free"] + 1e-4
    assert first["two"] - first["free"] == pytest.approx(2 * (first["one"] - first["free"]), rel=1e-3)
    resumed = train(RUSTING_STEEL, tmp_path / "resumed", _anchored_config(1.0), progress=False, resume=True)
    assert resumed["final_loss"] == results["one"]["final_loss"]
    _same_run(tmp_path / "one", tmp_path / "resumed")


def test_an_anchor_needs_a_frame_phase_and_a_teacher():
    good = _anchored_config(0.5)
    good.check()
    assert TrainConfig.from_dict(json.loads(json.dumps(good.to_dict()))) == good  # config.json keeps it
    distil_phase = dataclasses.replace(good.phases[0], anchor=0.5)
    for bad in (
        _anchored_config(-1.0),
        dataclasses.replace(good, phases=(distil_phase, good.phases[1])),
        tiny_rgb_config(phases=(PhaseConfig("global", 4, 1, anchor=0.5),)),
    ):
        with pytest.raises(ConfigError, match=r"field 'phases\[\d\]\.anchor' must be 0, or positive on a frame phase"):
            bad.check()


def test_the_odes_programs_compile_while_its_teacher_trains(tmp_path, monkeypatch):
    """Every backend compile of the ODE's phases (its steps, inference losses and the teacher's states) happens on
    the compile thread while the teacher trains, none on the main thread after it; the run is byte for byte the
    one trained without that thread."""
    import threading

    import ndae.ode.train as train_module

    cfg = tiny_rgb_config(  # 18^2: a size no other test compiles, so this run's programs are compiled here
        size=18,
        teacher_phases=(PhaseConfig("global", 4, 1, lr=1e-2),),
        phases=(PhaseConfig("distil", 4, 2, lr=1e-2), PhaseConfig("global", 4, 2, fresh_optimizer=True, lr=2e-3)),
        warmup="seeded",
        eval_every=2,
        checkpoint_every=4,
    )
    cfg.check()
    events: list[str] = []
    teacher, caller = train_module._teacher, threading.current_thread().name

    def marked_teacher(*args, **kwargs):
        done = teacher(*args, **kwargs)
        events.append("teacher done")
        return done

    def listener(name, seconds, **kwargs):
        if name == "/jax/core/compile/backend_compile_duration":
            events.append(threading.current_thread().name)

    monkeypatch.setattr(train_module, "_teacher", marked_teacher)
    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        train(RUSTING_STEEL, tmp_path / "warm", cfg, progress=False)
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)
    after = events[events.index("teacher done") + 1 :]
    assert events.count("ndae-compile") >= 6  # two steps, two inference losses, the teacher's state and states
    assert caller not in after, events

    unstarted = threading.Thread(target=lambda: None)
    monkeypatch.setattr(train_module._Compiling, "__init__", lambda self, *args: setattr(self, "thread", unstarted))
    train(RUSTING_STEEL, tmp_path / "cold", cfg, progress=False)
    _same_run(tmp_path / "warm", tmp_path / "cold")


class _Step(Model):
    """A stand-in teacher model (no field) whose state is 0 up to t = 7 and 1 after it."""

    def __call__(self, t, noise):
        return jnp.broadcast_to(jnp.where(t > 7.0, 1.0, 0.0), noise.shape)


def test_a_teachers_clock_maps_the_odes_times_onto_its_own():
    """ODE frames at 0, 2, 10 that the teacher trained at 0, 7, 10: the teacher's step at its t = 7 comes at the
    ODE's t = 2, and between the knots the times map linearly (ODE 6 -> 7 + 4/8 x 3 = 8.5)."""
    clock = teacher_clock(np.array([0.0, 2.0, 10.0]), np.array([0.0, 7.0, 10.0]))
    teacher, noise = Teacher(_Step(None, {}), shown=2, clock=clock), jnp.zeros((2, 2, 3))
    assert [float(teacher.state(noise, jnp.float32(t))[0, 0, 0]) for t in (1.9, 2.1, 6.0)] == [0.0, 1.0, 1.0]
    assert teacher.state(noise, jnp.float32(1.0)).shape == (2, 2, 2)
    assert float(jnp.interp(6.0, *clock)) == pytest.approx(8.5)
    assert teacher_clock(np.array([0.0, 2.0, 10.0]), np.array([0.0, 2.0, 10.0])) is None  # the same times: none


def test_a_teacher_on_its_own_times_is_not_retimed():
    quick = preset("svbrdf", "quick")
    assert (quick.retime, quick.retime_cap, quick.teacher_own_times) == (0.5, 4.0, True)
    teacher = quick.teacher_config()
    assert (teacher.retime, teacher.retime_window, teacher.retime_cap, teacher.teacher_own_times) == (
        0.0,
        1,
        0.0,
        False,
    )
    both = dataclasses.replace(quick, teacher_own_times=False).teacher_config()  # the teacher retimed as the ODE is
    assert (both.retime, both.retime_cap) == (0.5, 4.0)
    rgb = preset("rgb", "quick")
    assert not rgb.teacher_own_times and rgb.teacher_config().retime == rgb.retime == 0.5
    with pytest.raises(ConfigError, match="^field 'teacher_own_times' is on but the run has no 'teacher_phases'"):
        dataclasses.replace(preset("svbrdf", "direct"), teacher_own_times=True).check()


def test_a_retimed_run_learns_from_a_teacher_on_the_frames_own_times(distilled, tmp_path, monkeypatch):
    """The tiny distilled run retimed by half with ``teacher_own_times``: its teacher is the run on the frames' own
    times to the bit, and the ODE's targets are the teacher's states at the frame time each of its times stands for
    (the teacher every distil step asks, recorded)."""
    import ndae.ode.train as train_module
    from ndae.ode.features import WeightsSource

    asked = []
    original = train_module.teacher_state
    monkeypatch.setattr(train_module, "teacher_state", lambda t, *args: asked.append(t) or original(t, *args))
    root, cfg, _ = distilled
    own_cfg = dataclasses.replace(cfg, retime=0.5, teacher_own_times=True)
    train(COPPER, tmp_path / "run", own_cfg, progress=False)
    teacher_file = f"{TEACHER}/checkpoint.ndae"
    assert (tmp_path / "run" / teacher_file).read_bytes() == (root / "straight" / teacher_file).read_bytes()
    meta = json.loads((tmp_path / "run" / "config.json").read_text())
    teacher_meta = json.loads((tmp_path / "run" / TEACHER / "config.json").read_text())
    assert teacher_meta["retime"] == 0.0 and teacher_meta["exemplar_times"] == meta["exemplar_clock"]
    ode_times, own_times = (np.asarray(meta[k], np.float32) for k in ("exemplar_times", "exemplar_clock"))
    assert np.abs(ode_times - own_times).max() > 0.05  # the ODE's frames are retimed
    teacher = asked[-1]
    assert len(asked) >= cfg.iters and all(t is teacher for t in asked[-cfg.iters :])
    assert [np.asarray(k).tolist() for k in teacher.clock] == [ode_times.tolist(), own_times.tolist()]
    noise = jax.random.normal(jax.random.PRNGKey(3), (cfg.crop, cfg.crop, cfg.unet.channels))
    for k in (2, 5):
        want = np.asarray(teacher.model(jnp.float32(own_times[k]), noise)[..., : teacher.shown])
        assert np.asarray(teacher.state(noise, jnp.float32(ode_times[k]))) == pytest.approx(want, abs=1e-5)
    plain_times = json.loads((root / "straight" / "config.json").read_text())["exemplar_times"]
    plain, _ = train_module._teacher(
        COPPER, root / "straight", cfg, False, None, WeightsSource(), np.asarray(plain_times)
    )
    assert plain.clock is None  # a run on its teacher's times: no clock

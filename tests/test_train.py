"""Training: Alg. 1's schedule, exact resume, the log, checkpoints, NaN and stiffness handling, run-folder errors."""

from __future__ import annotations

import dataclasses
import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ndae.ode.checkpoint import CHECKPOINT, RunError, load_checkpoint
from ndae.ode.config import ConfigError, PhaseConfig
from ndae.ode.exemplar import Exemplar
from ndae.ode.projection import VARIANTS, RGBVariant
from ndae.ode.sample import load_run
from ndae.ode.solve import StiffODEError
from ndae.ode.supervision import Supervision
from ndae.ode.train import NaNLossError, Plateau, cosine_lr, train


def _params(run):
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(eqx.filter(load_run(run).model, eqx.is_inexact_array))]


def _exemplar(times):
    return Exemplar(np.zeros((len(times), 1, 1, 3), np.float32), np.asarray(times, np.float32), "x")


def test_stratified_supervision_times():
    dense = Supervision(_exemplar(np.linspace(0.0, 5.0, 11)), sparse=False)  # frames every 0.5
    assert dense.refresh(6) == 6 and dense.pick(0, 6, 0.7) == (0.0, 0)
    assert dense.pick(1, 6, 0.0) == (0.0, 0)
    t, j = dense.pick(1, 6, 0.999)
    assert t == pytest.approx(0.999) and j == 1  # the frame shown at t: the last one at or before it
    t, j = dense.pick(5, 6, 0.5)
    assert t == pytest.approx(4.5) and j == 9
    # trained on the first 60% only (frames up to t = 3): the strata divide [0, 3]
    assert dense.__class__(_exemplar(np.linspace(0.0, 3.0, 7)), False).pick(5, 6, 0.999)[0] == pytest.approx(2.9994)


def test_key_frame_supervision_uses_frame_times_in_increasing_order():
    keys = Supervision(_exemplar([0.0, 1.0, 2.5, 3.75, 5.0]), sparse=True)
    r = keys.refresh(6)
    assert r == 5  # a cycle no longer than there are key frames: one per stratum
    for u in (0.0, 0.5, 0.999):
        picks = [keys.pick(k, r, u) for k in range(r)]
        assert picks == [(0.0, 0), (1.0, 1), (2.5, 2), (3.75, 3), (5.0, 4)]
    many = Supervision(_exemplar(np.arange(20.0)), sparse=True)  # 19 later frames over 5 strata: 3 or 4 each
    draws = {k: {many.pick(k, 6, u)[1] for u in np.linspace(0, 0.999, 50)} for k in range(1, 6)}
    assert sorted(set().union(*draws.values())) == list(range(1, 20))  # every frame can be drawn ...
    assert all(max(draws[k]) < min(draws[k + 1]) for k in range(1, 5))  # ... and the strata keep times increasing
    assert all(many.pick(k, 6, u)[0] == many.pick(k, 6, u)[1] for k in range(6) for u in (0.1, 0.9))


def test_plateau_halves_with_floor():
    p = Plateau(lr=4e-4)
    assert not p.update(1.0, 100, patience=200, floor=1e-4)
    assert not p.update(1.0, 250, 200, 1e-4)
    assert p.update(1.0, 300, 200, 1e-4) and p.lr == pytest.approx(2e-4)
    assert not p.update(0.5, 400, 200, 1e-4)  # improvement resets
    assert p.update(0.6, 600, 200, 1e-4) and p.lr == pytest.approx(1e-4)
    assert not p.update(0.6, 900, 200, 1e-4) and p.lr == pytest.approx(1e-4)  # floor
    below = Plateau(lr=1e-4)  # a phase that starts below the floor (the RGB quick preset's frame phase) stays there
    assert not below.update(1.0, 0, 200, 2.5e-4) and not below.update(1.0, 900, 200, 2.5e-4) and below.lr == 1e-4


def test_cosine_decay_from_the_phase_rate_to_the_floor():
    assert cosine_lr(1e-3, 5e-5, 0, 400) == pytest.approx(1e-3)
    assert cosine_lr(1e-3, 5e-5, 200, 400) == pytest.approx(5.25e-4)  # half way: the mean of the two
    assert cosine_lr(1e-3, 5e-5, 100, 400) == pytest.approx(5e-5 + 9.5e-4 * (1 + 2**-0.5) / 2)
    assert cosine_lr(1e-3, 5e-5, 400, 400) == cosine_lr(1e-3, 5e-5, 900, 400) == pytest.approx(5e-5)


def test_decay_phase_follows_its_cosine_and_resumes_exactly(spots_gif, tmp_path, tiny_config):
    """A phase with ``decay`` sets the rate of every iteration from its cosine, from the phase's own rate (not the
    one the phase before it ended on), and a run stopped in the decay resumes on the same rates and losses."""
    cfg = dataclasses.replace(
        tiny_config,
        phases=(PhaseConfig("global", 3, 1, lr=2e-3), PhaseConfig("global", 6, 3, lr=1e-3, decay=4)),
        eval_every=2,
        checkpoint_every=2,
        lr_min=1e-4,
    )
    straight, split = tmp_path / "straight", tmp_path / "split"
    train(spots_gif, straight, cfg, progress=False)
    train(spots_gif, split, cfg, progress=False, stop_after=6)
    train(spots_gif, split, cfg, progress=False, resume=True)
    log = [json.loads(line) for line in (straight / "log.jsonl").read_text().splitlines()]
    decayed = [cosine_lr(1e-3, 1e-4, k, 4) for k in range(6)]
    assert [r["lr"] for r in log[3:]] == pytest.approx(decayed) and decayed[-2:] == [1e-4, 1e-4]
    assert [r["lr"] for r in log[:3]] == [2e-3] * 3
    resumed = [json.loads(line) for line in (split / "log.jsonl").read_text().splitlines()]
    assert [(r["lr"], r["loss"]) for r in resumed] == [(r["lr"], r["loss"]) for r in log]
    for a, b in zip(_params(straight), _params(split)):
        np.testing.assert_array_equal(a, b)


def test_decay_needs_the_phase_rate_and_scales_with_the_phase():
    from ndae.ode.config import preset

    base = preset("rgb", "long")
    with pytest.raises(ConfigError, match=r"phases\[1\]\.decay"):
        dataclasses.replace(base, phases=(base.phases[0], PhaseConfig("global", 10, 6, decay=10))).check()
    cosine = PhaseConfig("global", 4500, 6, lr=1e-3, decay=4500)  # 500 + 4,500 iterations, the decay over the second
    cfg = dataclasses.replace(base, phases=(dataclasses.replace(base.phases[0], iters=500), cosine))
    assert [p.decay for p in cfg.with_iters(2500).phases] == [0, 2250]
    assert cfg.extended_to(cfg.iters + 500).phases[1].decay == 4500  # the iterations past it stay at the floor


def test_resume_reproduces_uninterrupted_run(spots_gif, tmp_path, tiny_config):
    straight, split = tmp_path / "straight", tmp_path / "split"
    train(spots_gif, straight, tiny_config, progress=False)
    res = train(spots_gif, split, tiny_config, progress=False, stop_after=5)  # interrupted after iteration 5
    assert res["iters_done"] == 5
    # the checkpoint of iteration 4 is what is left; iteration 5's log line is dropped on resume
    train(spots_gif, split, tiny_config, progress=False, resume=True)
    for a, b in zip(_params(straight), _params(split)):
        np.testing.assert_array_equal(a, b)
    log_a = [json.loads(line) for line in (straight / "log.jsonl").read_text().splitlines()]
    log_b = [json.loads(line) for line in (split / "log.jsonl").read_text().splitlines()]
    assert [r["iter"] for r in log_b] == list(range(8))
    assert [r["loss"] for r in log_a] == [r["loss"] for r in log_b]


def test_log_schedule_and_files(spots_gif, tmp_path, tiny_config):
    run = tmp_path / "run"
    train(spots_gif, run, tiny_config, progress=False)
    log = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    assert len(log) == 8
    for rec in log:
        assert {"iter", "loss", "steps", "lr", "seconds"} <= set(rec)
        assert rec["steps"] >= 1 and rec["seconds"] > 0 and np.isfinite(rec["loss"])
    # R = 3: refresh at iterations 0, 3, 6 from t_I to t_S; others continue from the previous time
    for rec in log:
        if rec["iter"] % 3 == 0:
            assert rec["t0"] == tiny_config.t_warmup and rec["t1"] == tiny_config.t_start
        else:
            assert rec["t0"] == log[rec["iter"] - 1]["t1"] and rec["t1"] > rec["t0"] - 1e-6
    assert [r["iter"] for r in log if "eval_loss" in r] == [3, 7]
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["kind"] == "rgb" and cfg["feature_net"]["features"] == "random-multiscale-v1"
    assert cfg["libraries"]["jax"] == jax.__version__ and set(cfg["libraries"]) >= {"jaxlib", "diffrax", "numpy"}
    assert cfg["device"]["backend"] == "cpu" and cfg["device"]["cpu"] not in ("", "unknown")
    assert sorted(p.name for p in (run / "previews").iterdir()) == ["iter_000004.png", "iter_000008.png"]


def test_loss_falls(spots_gif, tmp_path, tiny_config):
    cfg = dataclasses.replace(
        tiny_config, phases=(PhaseConfig("global", 90, 1),), eval_every=90, checkpoint_every=90, lr=1e-2
    )
    run = tmp_path / "run"
    train(spots_gif, run, cfg, progress=False)
    log = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    first = np.mean([r["loss"] for r in log[:6]])
    last = np.mean([r["loss"] for r in log[-6:]])
    assert last < 0.3 * first, (first, last)


class NaNVariant(RGBVariant):
    """An RGB variant whose loss is NaN: a class of its own, so that the training step compiled for it (steps are
    shared by every run of a process with the same static arguments) is not the one other tests use."""

    def loss(self, *args):
        return super().loss(*args) * jnp.nan


def test_nan_loss_stops_and_keeps_last_checkpoint(spots_gif, tmp_path, tiny_config, monkeypatch):
    run = tmp_path / "run"
    train(spots_gif, run, tiny_config, progress=False, stop_after=4)
    before = (run / CHECKPOINT).read_bytes()
    monkeypatch.setitem(VARIANTS, "rgb", NaNVariant)
    with pytest.raises(NaNLossError, match="iteration 4") as e:
        train(spots_gif, run, tiny_config, progress=False, resume=True)
    assert "\n" not in str(e.value) and "untouched" in str(e.value)
    assert (run / CHECKPOINT).read_bytes() == before


def test_stiff_field_stops_with_clear_error(spots_gif, tmp_path, tiny_config, monkeypatch):
    original = RGBVariant.init_model

    def stiff(self, unet, key):
        m = original(self, unet, key)
        return eqx.tree_at(lambda m: m.field.head.weight, m, jnp.full(m.field.head.weight.shape, 300.0))

    monkeypatch.setattr(RGBVariant, "init_model", stiff)
    cfg = dataclasses.replace(tiny_config, max_steps=4)
    with pytest.raises(StiffODEError, match="max_steps=4"):
        train(spots_gif, tmp_path / "run", cfg, progress=False)


def test_run_folder_errors(spots_gif, tmp_path, tiny_config):
    run = tmp_path / "run"
    train(spots_gif, run, tiny_config, progress=False, stop_after=4)
    with pytest.raises(RunError, match="already holds a run"):
        train(spots_gif, run, tiny_config, progress=False)
    with pytest.raises(RunError, match="of kind 'rgb', not 'svbrdf'"):
        train(spots_gif, run, dataclasses.replace(tiny_config, kind="svbrdf"), progress=False, resume=True)
    data = (run / CHECKPOINT).read_bytes()
    (run / CHECKPOINT).write_bytes(data[: len(data) // 2])
    with pytest.raises(RunError, match="corrupt or incompatible checkpoint") as e:
        load_run(run)
    assert "\n" not in str(e.value)
    (run / CHECKPOINT).write_bytes(b"garbage")
    with pytest.raises(RunError, match="bad magic"):
        load_checkpoint(run / CHECKPOINT, None)


def test_new_times_do_not_recompile(spots_gif, tmp_path, tiny_config):
    """Times are traced: after the first iteration, new supervision times (and refreshes) reuse the compiled step;
    a second run of the same shapes and loss in the process (a resume, another learning rate) compiles neither its
    step nor its inference loss again."""
    from ndae.ode import train as T

    counts = []
    original = T.make_train_step

    def counting(opt, cfg, dynamics):
        step = original(opt, cfg, dynamics)
        counts.append(step)
        return step

    import unittest.mock as um

    import jax

    compiled = []  # JAX reports every backend compile with the function's name
    jax.monitoring.register_event_duration_secs_listener(
        lambda event, _, **kw: (
            compiled.append(kw.get("fun_name")) if event.endswith("backend_compile_duration") else None
        )
    )
    cfg = dataclasses.replace(tiny_config, penalty_weight=99.0)  # a loss of its own: no other test compiled it
    with um.patch.object(T, "make_train_step", counting):
        train(spots_gif, tmp_path / "run", cfg, progress=False)
    assert len(counts) == 1 and cfg.iters >= 8  # one step function, many iterations with new times ...
    assert (compiled.count("jit(step)"), compiled.count("jit(evaluate)")) == (1, 1)  # ... compiled once
    train(spots_gif, tmp_path / "again", dataclasses.replace(cfg, lr=1e-2), progress=False)
    assert (compiled.count("jit(step)"), compiled.count("jit(evaluate)")) == (1, 1)


def test_kinetic_penalty_enters_the_loss(spots_gif, tmp_path, tiny_config):
    """The same first iteration with and without the kinetic-energy penalty: the field starts at dz/dt = 0, so the
    loss is the same; after a step the penalised run's field moves and its loss includes the energy."""
    cfg = dataclasses.replace(tiny_config, phases=(PhaseConfig("global", 3, 1),))
    train(spots_gif, tmp_path / "plain", cfg, progress=False)
    train(spots_gif, tmp_path / "kinetic", dataclasses.replace(cfg, kinetic=10.0), progress=False)
    plain, kin = (
        [json.loads(x)["loss"] for x in (tmp_path / r / "log.jsonl").read_text().splitlines()]
        for r in ("plain", "kinetic")
    )
    assert kin[0] == pytest.approx(plain[0], rel=1e-6)
    assert kin[1:] != plain[1:]
    assert json.loads((tmp_path / "kinetic" / "config.json").read_text())["kinetic"] == 10.0


def test_a_phase_sets_its_own_kinetic_penalty(spots_gif, tmp_path, tiny_config):
    """A penalty on the second phase only: the first phase is the plain run's bit for bit; the second phase's first
    iteration (the same model) adds the energy, so its loss is higher; config.json keeps the phase's weight. The
    phase's weight overrides the config's both ways, and a negative one or one on the zeroth-order model is refused
    (a teacher's phase by its name in the run's config)."""
    plain = dataclasses.replace(tiny_config, phases=(PhaseConfig("global", 3, 1), PhaseConfig("global", 3, 1)))
    second = dataclasses.replace(plain, phases=(plain.phases[0], PhaseConfig("global", 3, 1, kinetic=10.0)))
    train(spots_gif, tmp_path / "plain", plain, progress=False)
    train(spots_gif, tmp_path / "second", second, progress=False)
    a, b = (
        [json.loads(x)["loss"] for x in (tmp_path / r / "log.jsonl").read_text().splitlines()]
        for r in ("plain", "second")
    )
    assert b[:3] == a[:3] and b[3] > a[3] * (1 + 1e-4)
    assert json.loads((tmp_path / "second" / "config.json").read_text())["phases"][1]["kinetic"] == 10.0
    assert [c.kinetic for c in map(second.at_phase, second.phases)] == [0.0, 10.0]
    off = dataclasses.replace(second, kinetic=0.5, phases=(PhaseConfig("global", 3, 1, kinetic=0.0),))
    assert off.at_phase(off.phases[0]).kinetic == 0.0
    with pytest.raises(ConfigError, match=r"field 'phases\[0\].kinetic' must not be negative"):
        dataclasses.replace(plain, phases=(PhaseConfig("global", 3, 1, kinetic=-1.0),)).check()
    with pytest.raises(ConfigError, match=r"field 'phases\[1\].kinetic' must be 0 for order 0"):
        dataclasses.replace(second, order=0).check()
    from ndae.ode.config import preset

    distilled = preset("rgb", "quick")  # a teacher's phase is named as the run's config lists it
    teacher = (distilled.teacher_phases[0], dataclasses.replace(distilled.teacher_phases[1], kinetic=0.1))
    with pytest.raises(ConfigError, match=r"field 'teacher_phases\[1\].kinetic' must be 0 for order 0"):
        dataclasses.replace(distilled, teacher_phases=teacher).check()
    teacher = (distilled.teacher_phases[0], dataclasses.replace(distilled.teacher_phases[1], refresh=0))
    with pytest.raises(ConfigError, match=r"field 'teacher_phases\[1\].refresh' must be positive"):
        dataclasses.replace(distilled, teacher_phases=teacher).check()


@pytest.mark.parametrize("warmup", ["solve", "direct"])
def test_warmup_training_cleans_the_first_frame(tmp_path, warmup):
    """A short warm-up-only run (R = 1) of the quick network on the bundled rusting steel at 16^2. Solved warm-up
    (the paper's): the first frame starts as the initial noise (the field is zero at initialisation) and comes
    measurably closer to the smooth steel's gradient energy. Direct warm-up (the quick preset's): it starts flat
    grey (the network's zero output) and gains the steel's texture, without the noise's roughness."""
    from conftest import RUSTING_STEEL

    from ndae.metrics.figures import looks_like
    from ndae.ode.config import preset
    from ndae.ode.exemplar import load_exemplar
    from ndae.ode.sample import sample_images

    cfg = dataclasses.replace(
        preset("rgb", "quick"),
        teacher_phases=(),
        size=16,
        phases=(PhaseConfig("global", 60, 1, lr=3e-3),),
        eval_every=60,
        checkpoint_every=60,
        features="random",
        warmup=warmup,
    )
    target = load_exemplar(RUSTING_STEEL, 16, 99, 0.0, 5.0).frames[0]
    train(RUSTING_STEEL, tmp_path / "run", cfg, progress=False)
    loaded = load_run(tmp_path / "run")
    noise = loaded.variant.noise(jax.random.PRNGKey(3), 16, cfg.unet.channels)
    untrained = noise if warmup == "solve" else jnp.zeros_like(noise)  # what the untrained field gives at t_S
    before = looks_like(np.clip(np.asarray(loaded.variant.appearance(loaded.model, untrained)), 0, 1), target)
    after = looks_like(sample_images(loaded, 16, np.zeros(1, np.float32), seed=3)[0][0], target)
    if warmup == "solve":
        assert before[1] > 4.0  # noise of std 0.5 around grey: far rougher than clean steel
        assert after[1] < 0.6 * before[1]
    else:
        assert before[1] == 0.0  # one flat colour
        assert 0.25 < after[1] < 2.0 and after[0] < 0.6 * before[0]


@pytest.mark.parametrize("kind", ["rgb", "svbrdf"])
def test_long_preset_is_the_quick_recipe_with_more_work(kind):
    """RGB long: quick's recipe at twice the size; svBRDF long: at quick's size, teacher and ODE twice as wide as
    quick's teacher, regressed twice as long on a cosine (so its figures compare with quick's at the same size)."""
    from ndae.ode.config import preset
    from ndae.ode.projection import VARIANTS

    quick, long = preset(kind, "quick"), preset(kind, "long")
    long.check()
    assert VARIANTS[kind].ode_size(long) % long.unet.multiple == 0
    assert long.order == quick.order == 1
    recipe = quick.teacher_phases
    assert long.teacher_phases == recipe
    if kind == "rgb":  # quick's teacher and phases at 64^2, the regression penalised, the frame phase anchored
        assert long.size == 2 * quick.size and long.unet == quick.unet
        assert long.warmup == quick.warmup == "seeded" and long.kinetic == 0.0
        got = [(p.loss, p.refresh, p.lr, p.kinetic, p.anchor) for p in long.phases]
        assert got == [("distil", 11, 1e-3, 0.1, 0.0), ("global", 6, 1e-4, None, 0.1)]
        assert [long.at_phase(p).kinetic for p in long.phases] == [0.1, 0.0]
        assert long.iters > quick.iters and long.lr_min < quick.lr_min
    else:  # the svBRDF long teacher and ODE: quick's teacher twice as wide, 7,700 iterations of regression on a
        # cosine (twice as many as quick's before its contrast term, which long has not been measured with)
        assert (long.size, long.crop, long.warmup) == (quick.size, quick.crop, quick.warmup) == (64, 32, "direct")
        narrow = quick.teacher_config().unet
        assert long.unet == dataclasses.replace(narrow, widths=tuple(2 * w for w in narrow.widths))
        assert long.teacher_config().unet == long.unet and not long.teacher_widths
        (distil,) = long.phases
        assert (distil.loss, distil.refresh, distil.lr) == (quick.phases[0].loss, quick.phases[0].refresh, 1e-3)
        assert distil.iters == 7700 and distil.decay == distil.iters and long.lr_min == quick.lr_min
        assert long.at_phase(distil).gradient_weight == 0.0 and quick.at_phase(quick.phases[0]).gradient_weight == 10.0
        same = ("retime_cap", "teacher_own_times", "colour_weight")
        assert all(getattr(long, f) == getattr(quick, f) for f in same) and long.teacher_own_times
    same = ("noise_std", "features", "fallback_features", "t_warmup", "t_start", "t_end", "frames", "crops", "retime")
    assert all(getattr(long, f) == getattr(quick, f) for f in same) and long.retime == 0.5

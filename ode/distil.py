"""The zeroth-order model as the ODE's teacher: ``distil`` phases regress the ODE's states onto a trained zeroth-order
run's.

The zeroth-order model (ode.dynamics.ZerothOrder) learns an exemplar's process in a fraction of the ODE's time, and
its whole trajectory is one network pass per time; the ODE learns continuation past t_E and dynamics transfer, which
the direct map cannot give. A run with ``teacher_phases`` trains that model first (in its ``teacher/`` folder, a run
of its own: resumable, its log and previews there), then its ``distil`` phases follow Alg. 1 as every phase does,
with one change: the target of iteration k of a refresh cycle is the teacher's state for the cycle's noise at the
iteration's time, not an exemplar frame (the mean squared difference of the channels with a meaning, ode.losses.distil).
The cycle's noise is drawn from its first iteration's key, so a resumed run draws the same without storing it. A
retimed run's teacher may train on the frames' own times instead (``teacher_own_times``); its clock then maps each of
the ODE's times onto the frame time it stands for.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .projection import Model

TEACHER = "teacher"  # the teacher's run folder, inside the run that learns from it


class Teacher(eqx.Module):
    """A trained zeroth-order model; its states are cut to the ``shown`` channels (the free ones are the ODE's).
    ``clock``: matching knots (the ODE's frame times, the teacher's), piecewise linear between them, where the two
    trained the frames at different times (``teacher_own_times`` on a retimed run); None: the same times."""

    model: Model
    shown: int = eqx.field(static=True)
    clock: tuple[Float[Array, " n"], Float[Array, " n"]] | None = None

    def state(self, noise: Float[Array, "s s c"], t: Float[Array, ""]) -> Float[Array, "s s k"]:
        if self.clock is not None:
            t = jnp.interp(t, *self.clock)
        return self.model(t, noise)[..., : self.shown]


def teacher_clock(
    student: Float[np.ndarray, " n"], teacher: Float[np.ndarray, " n"]
) -> tuple[Float[Array, " n"], Float[Array, " n"]] | None:
    """A :class:`Teacher`'s clock from the frame times the ODE and the teacher trained on (None where they agree)."""
    student, teacher = np.asarray(student, np.float32), np.asarray(teacher, np.float32)
    return None if np.array_equal(student, teacher) else (jnp.asarray(student), jnp.asarray(teacher))


@eqx.filter_jit
def teacher_state(teacher: Teacher, noise: Float[Array, "s s c"], t: Float[Array, ""]) -> Float[Array, "s s k"]:
    return teacher.state(noise, t)


@eqx.filter_jit
def teacher_states(teacher: Teacher, noise: Float[Array, "s s c"], ts: Float[Array, " n"]) -> Float[Array, "n s s k"]:
    return jax.lax.map(lambda t: teacher.state(noise, t), ts)

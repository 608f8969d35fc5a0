"""The paper's metrics (Tab. 1): realism (Gram distance and SWD to the exemplar frame at the same time) and
coherence (non-straightness of the frames' feature trajectory)."""

from .texture import by_time, non_straightness, realism

__all__ = ["by_time", "non_straightness", "realism"]

"""The paper's learning units, each a small pure function over its own state.

critic      TD error and critic increment
actor       CACLA gate and actor increment; optax transformations for the per-trial update
exploration the low-passed Gaussian Phi and the V-dependent amplitude (Eq. 7 / Eq. 10)
ico         the ICO exploration unit (nearest landmark, lock, output, w1 learning)
policy      Algorithm 1, the final output unit, with the experiments' clips
"""
from lmnav.learner import actor, critic, exploration, ico, policy

__all__ = ["actor", "critic", "exploration", "ico", "policy"]

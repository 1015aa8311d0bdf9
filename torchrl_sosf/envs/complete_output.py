"""Skipping EnvBase's output post-processing for envs whose outputs are already complete.

EnvBase post-processes every step/reset output: it reshapes the reward and fills in
missing done keys (``_complete_done``), which can cost as much as a simulator step.
An env whose ``_step``/``_reset`` always write reward/done/terminated/truncated with
their final shapes and dtypes makes that work a no-op, and can skip it by listing
:class:`CompleteOutputMixin` before its EnvBase base class. ``ReacherEnv`` and
``DoomStackEnv`` do (their ``test_*proc_data_is_noop`` tests check that EnvBase's own
processing leaves their outputs unchanged). With ``run_type_checks`` on, or for an
output the env did not produce, EnvBase's processing runs as usual. (The overrides of
EnvBase's private hooks live in :class:`torchrl_sosf._compat.EnvOutputHooks`.)
"""

from __future__ import annotations

import torch
from torchrl.envs import EnvBase  # noqa: F401 - the docstring example's base

from torchrl_sosf._compat import EnvOutputHooks

__all__ = ["CompleteOutputMixin"]


class CompleteOutputMixin(EnvOutputHooks):
    """Returns the env's own complete outputs without EnvBase's post-processing.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Categorical, Composite, Unbounded
        >>> class Counter(CompleteOutputMixin, EnvBase):
        ...     def __init__(self):
        ...         super().__init__(batch_size=())
        ...         self.observation_spec = Composite(count=Unbounded(shape=(1,)))
        ...         self.action_spec = Categorical(2)
        ...         self.reward_spec = Unbounded(shape=(1,))
        ...     def _out(self, count):
        ...         false = torch.zeros(1, dtype=torch.bool)
        ...         return TensorDict(count=count, reward=count.clone(), done=false,
        ...                           terminated=false.clone(), truncated=false.clone())
        ...     def _reset(self, td=None):
        ...         return self._out(torch.zeros(1)).exclude("reward")
        ...     def _step(self, td):
        ...         return self._out(td["count"] + 1)
        ...     def _set_seed(self, seed):
        ...         pass
        >>> Counter().rollout(3)["next", "count"].flatten().tolist()
        [1.0, 2.0, 3.0]
    """

    _DONE_KEYS = ("done", "terminated", "truncated")
    # provided by EnvBase (annotation only: nothing is shadowed)
    batch_size: torch.Size

    def _owns_output(self, data) -> bool:
        try:
            keys = data.keys()
            return all(k in keys for k in self._DONE_KEYS) and data.batch_size == self.batch_size
        except Exception:  # pragma: no cover
            return False

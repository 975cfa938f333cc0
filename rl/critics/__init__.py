"""Critics: map observations and the C candidate actions to Q values (B, C), for B
independent trials at once (thesis ch. 4–5, appendix A).

Every critic has the same four-call interface (:class:`~rl.critics.Critic`; the protocols
of :mod:`rl.critics.protocol` name what each trainer needs beyond it), used by the
trainers once per step:

- ``q_values(obs)`` → (B, C): Q for the candidate actions;
- ``commit(action)`` → the *memory* of the choice (B, …): what :meth:`update` needs to
  move Q(s, a) later — a table index, a network input, an echo-state feature vector;
  recurrent critics also advance their state here;
- ``update(memory, target, rate, mask)`` → TD errors (B,): a step of Q(s, a) towards
  ``target`` on the masked trials (closed-form critics are fitted by their trainer);
- ``reset(mask, obs)``: a new episode for the masked trials, whose first observations
  are ``obs`` (B, M) (recurrent critics may start their memory from it).

Actions enter a critic's model through an encoding (:func:`action_encoding`): the action's
value where actions are forces or torques (the thesis's (−1, 0, +1)), one-hot otherwise.
"""

from ._common import EPISODE_STARTS, action_encoding, default_actions
from .echo import EchoStateFeatures
from .esn import ESNCritic
from .factory import esn_critic
from .fnn import FNNCritic
from .mixture import MixtureCritic
from .population import VotingCritic
from .protocol import (
    Critic,
    EchoStateCritic,
    FullStateCritic,
    GatedCritic,
    LinearReadoutCritic,
    SparseTDCritic,
    StatisticsLayout,
    TDCritic,
    require,
)
from .rest import RestStateTable
from .table import TableCritic
from .tiles import TileCoder, TileCodingCritic

__all__ = [
    "EPISODE_STARTS",
    "Critic",
    "ESNCritic",
    "EchoStateCritic",
    "EchoStateFeatures",
    "FNNCritic",
    "FullStateCritic",
    "GatedCritic",
    "LinearReadoutCritic",
    "MixtureCritic",
    "RestStateTable",
    "SparseTDCritic",
    "StatisticsLayout",
    "TDCritic",
    "TableCritic",
    "TileCoder",
    "TileCodingCritic",
    "VotingCritic",
    "action_encoding",
    "default_actions",
    "esn_critic",
    "require",
]

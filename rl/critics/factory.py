"""One constructor for the three ESN critics an example can choose between."""

from __future__ import annotations

from .esn import ESNCritic
from .mixture import MixtureCritic
from .population import VotingCritic


def esn_critic(
    trials: int,
    hidden_size: int,
    *,
    components: int = 1,
    vote: int = 1,
    shrinkage: float = 3.0,
    **kwargs,
):
    """B = ``trials`` ESN critics (:class:`ESNCritic`'s ``kwargs``), or, with ``components``
    K > 1, mixture-of-readouts critics of K components gated on the echo state and shrunk
    towards their global readout (:class:`MixtureCritic`, ch. 7.3), or, with ``vote`` P > 1,
    agents of P voting members (:class:`VotingCritic`, ch. 4.7; member p of agent b is
    reservoir instance b·P + p, seeded (seed + b)·P + p, :meth:`VotingCritic.of_esn_critics`)."""
    if components > 1 and vote > 1:
        raise ValueError(f"choose components or vote, not both (got {components} and {vote})")
    if vote > 1:
        return VotingCritic.of_esn_critics(trials, vote, hidden_size=hidden_size, **kwargs)
    if components > 1:
        return MixtureCritic(
            trials, hidden_size, components=components, shrinkage=shrinkage, **kwargs
        )
    return ESNCritic(trials, hidden_size, **kwargs)

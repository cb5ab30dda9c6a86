"""Beyond the paper: Rein-EAD with a sided, state-reading policy, trained against the bank that USP
refreshes, beside the paper's Rein-EAD of the same run (the `rein_ead_sided` defender).

The paper's policy pi(b_t) is one Gaussian around a mean read from the belief. The sided variant
(`DefenderConfig.sided`) turns to one side per episode, a fair coin picking it, and its action head
reads the camera state and last action instead of b_t, so no patch can steer it; its online phase
re-makes bank patches by USP against the current defender every `refresh_every` rounds
(`OnlineConfig.refresh_every`): adversarial training with the evaluation's own attack, where the
paper's Rein-EAD involves none. Everything else is the run's: its backbone, OAPA bank and offline
phase (perception trained on uniform random actions, which no policy setting changes), its
online settings, and the random streams its online phase starts from, so its stage
(`train.baselines.sided_defender`) trains the very defender a run with these settings in its own
`defender` and `online` sections would.
Measured (docs/results.md, the policy's contribution): under USP it leads uniform random actions of its
own perception model by 3.9 to 11.6 points over three training seeds of the demo.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from reinead.errors import ConfigError, check_at_least
from reinead.models.defender import POLICY_INPUTS

if TYPE_CHECKING:  # the run's config holds this one (`BaselinesConfig`)
    from reinead.train.run_config import RunConfig


@dataclass(frozen=True)
class SidedConfig:
    """How the sided variant departs from the run's Rein-EAD.

    Attributes:
        policy_input: what its action head reads (`DefenderConfig.policy_input`): "state", the
            camera state and last action, or "belief", as the paper's.
        refresh_every: every this many online rounds, re-make bank patches by USP against the
            current defender (`OnlineConfig.refresh_every`; 0: never). With the OAPA bank alone
            the perception model soon solves every training episode at its first view and the
            policy learns little (USP ASR 37.3 % against 26.5 % with the refresh, uniform random
            actions of the same perception model 29.7 %; docs/results.md).
    """

    policy_input: str = "state"
    refresh_every: int = 20

    def __post_init__(self) -> None:
        if self.policy_input not in POLICY_INPUTS:
            raise ConfigError(f"sided.policy_input must be one of {', '.join(POLICY_INPUTS)}, "
                              f"got {self.policy_input!r}")
        check_at_least(0, **{"sided.refresh_every": self.refresh_every})


def sided_run(run: RunConfig, settings: SidedConfig) -> RunConfig:
    """The run's config with the sided variant's policy and bank refresh in its sections."""
    return replace(run, defender=replace(run.defender, sided=True, policy_input=settings.policy_input),
                   online=replace(run.online, refresh_every=settings.refresh_every))

"""The sided variant beyond the paper (`train.sided`): trained beside the paper's Rein-EAD of a run,
on its backbone, bank and offline phase, it is the very defender a run with its settings trains."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from reinead.errors import ConfigError
from reinead.train.baselines import train_baselines
from reinead.train.run_config import BaselinesConfig, preset
from reinead.train.sided import SidedConfig, sided_run
from reinead.train.stages import train_stages
from reinead.train.trained import load_trained


def test_the_sided_stage_trains_what_a_run_with_its_settings_trains(tmp_path):
    """Same weights to the bit: the heads drawn by the run's seed, the offline phase's perception
    model (its random policy knows nothing of the policy's settings), the online phase from the
    streams the run's own started from, with the bank refreshed as the variant asks."""
    run = preset("tiny")
    settings = SidedConfig(refresh_every=2)
    paper = train_stages(run, tmp_path / "paper", log=lambda line: None)
    made = train_baselines(paper, run, replace(BaselinesConfig(), sided=settings), ["rein_ead_sided"],
                           tmp_path / "paper" / "checkpoints")
    whole = train_stages(sided_run(run, settings), tmp_path / "whole", log=lambda line: None)
    sided, expected = made.models["sided_defender"].state_dict(), whole.defender.state_dict()
    assert sided.keys() == expected.keys() and all(torch.equal(sided[key], expected[key]) for key in sided)
    assert made.models["sided_defender"].config.sided and not paper.defender.config.sided
    assert any(not torch.equal(sided[key], value) for key, value in paper.defender.state_dict().items())
    assert (sided_run(run, settings).online.refresh_every, run.online.refresh_every) == (2, 0)
    again = train_baselines(paper, run, replace(BaselinesConfig(), sided=settings), ["rein_ead_sided"],
                            tmp_path / "paper" / "checkpoints")  # kept in the store with its settings
    assert again.seconds["sided"] == made.seconds["sided"]
    loaded, config = load_trained(tmp_path / "paper")
    with pytest.raises(ConfigError, match="the sided variant trains from the run's offline phase"):
        train_baselines(loaded, config, BaselinesConfig(), ["rein_ead_sided"], tmp_path / "other")


def test_the_sided_variants_settings_are_checked():
    with pytest.raises(ConfigError, match=r"sided\.policy_input must be one of belief, state"):
        SidedConfig(policy_input="image")
    with pytest.raises(ConfigError, match=r"sided\.refresh_every must be at least 0"):
        SidedConfig(refresh_every=-1)

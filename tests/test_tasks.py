"""The classification task against hand computations."""

import math

import pytest
import torch

from reinead.tasks import Classification


def test_loss_entropy_probability_and_correct_by_hand():
    task = Classification(3)
    outputs = torch.tensor([[0.0, 0.0, 0.0], [math.log(3.0), 0.0, 0.0]])
    labels = torch.tensor([1, 0])
    assert task.loss(outputs, labels).tolist() == pytest.approx([math.log(3), -math.log(3 / 5)])
    assert task.entropy(outputs)[0].item() == pytest.approx(math.log(3))
    assert task.target_probability(outputs, labels).tolist() == pytest.approx([1 / 3, 3 / 5])
    assert task.correct(outputs, labels).tolist() == [False, True]


def test_fuse_averages_probabilities_over_views():
    task = Classification(2)
    views = torch.log(torch.tensor([[[0.9, 0.1]], [[0.3, 0.7]]]))
    assert torch.exp(task.fuse(views))[0].tolist() == pytest.approx([0.6, 0.4])

"""HandNet reproduces paper 1 Table 1's trainable-weight counts and the §3.3 grid."""

import pytest
import torch

from teleopd.hand.model import HandNet, HandNetConfig, count_weights, feature_side, grid

# Paper 1 Table 1: (F, S, N, weights); all rows are binarized, C = 2.
TABLE_1 = [
    ((3, 5), 32, (160, 160), 564_194),
    ((5, 5), 32, (120, 80), 347_466),
    ((5, 5), 32, (160, 160), 467_426),
    ((3, 3), 32, (160, 80), 642_290),
    ((3, 5), 16, (160, 80), 275_778),
    ((5, 5), 32, (160, 80), 454_386),
    ((3, 5), 32, (120, 80), 419_914),
    ((5, 3), 32, (80, 80), 272_802),
    ((5, 3), 32, (160, 0), 522_562),  # U = 1, the paper writes the missing layer as 0
    ((3, 5), 32, (160, 80), 551_154),
]


@pytest.mark.parametrize("f,s,n,weights", TABLE_1)
def test_weight_counts_match_table_1(f, s, n, weights):
    u = sum(1 for k in n if k)
    assert count_weights(HandNet(HandNetConfig(c=2, f=f, s=s, u=u, n=n))) == weights


def test_floor_pooling_convention():
    # 50 -5+1 = 46 -> 23 -> 23-5+1 = 19 -> 9 (floor): the (5,5) rows only match with floor pooling.
    assert feature_side((5, 5)) == 9
    assert feature_side((3, 5)) == 10


def test_forward_shapes_and_softmax():
    model = HandNet(HandNetConfig(c=1, f=(5,), s=8, u=1, n=(80,), n_classes=3)).eval()
    x = torch.rand(4, 1, 50, 50)
    assert model(x).shape == (4, 3)
    p = model.probabilities(x)
    assert torch.allclose(p.sum(-1), torch.ones(4))


def test_grid_covers_section_3_3():
    configs = grid()
    # C=1: 2 F × 3 S × (3 + 9) N = 72; C=2: 4 F × 3 S × 12 N = 144
    assert len(configs) == len(set(configs)) == 216
    assert {c.c for c in configs} == {1, 2} and {c.s for c in configs} == {8, 16, 32}


def test_config_round_trip_and_validation():
    cfg = HandNetConfig(c=2, f=(5, 3), s=16, u=1, n=(120,))
    assert HandNetConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError):
        HandNetConfig(c=2, f=(3,), s=8, u=1, n=(80,))

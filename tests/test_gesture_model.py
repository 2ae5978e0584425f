"""MCCNN shapes (Table I / Fig. 2) and safe loading."""

import pytest
import torch

from teleopd.gesture import model as gm


def test_feature_maps_are_3x3_per_filter():
    assert gm.MCCNN.feature_side(100, (5, 4), 5) == 3  # 100 → 96 → 19 → 16 → 3
    net = gm.MCCNN()
    x = torch.rand(2, 1, 100, 100)
    ins = net.channel_inputs(x)
    assert [tuple(i.shape) for i in ins] == [(2, 1, 100, 100)] * 3
    c = net.channels[0]
    shapes = []
    h = ins[0]
    for layer in c:
        h = layer(h)
        shapes.append(tuple(h.shape[1:]))
    assert shapes == [(20, 96, 96), (20, 19, 19), (20, 19, 19), (50, 16, 16), (50, 3, 3), (50, 3, 3)]
    assert net.features(x).shape == (2, 3 * 50 * 9)
    assert net.hidden.out_features == 500
    assert net(x).shape == (2, 6)


def test_sobel_channels_are_fixed_eq2():
    net = gm.MCCNN()
    assert "sobel" not in net.state_dict() and all(p is not net.sobel for p in net.parameters())
    x = torch.zeros(1, 1, 100, 100)
    x[..., 50:] = 1.0  # vertical edge at column 50, bright on the right
    _, sx, sy = net.channel_inputs(x)
    assert sx[0, 0, 40, 49:51].tolist() == [1.0, 1.0] and sx.abs().sum() == 2 * 100
    assert sy.abs().sum() == 0


def test_save_load_roundtrip_and_mismatch(tmp_path):
    net = gm.MCCNN()
    p = tmp_path / "m.safetensors"
    gm.save(net, p, card={"note": "test"})
    back = gm.load(p)
    x = torch.rand(1, 1, 100, 100)
    assert torch.allclose(net(x), back(x))
    assert gm.card(p) == {"note": "test"}
    other = gm.MCCNN(hidden=64)
    gm.save(other, p)
    from safetensors.torch import load_file, save_file
    tensors = load_file(str(p))
    save_file(tensors, str(p), metadata={**net.architecture()})  # metadata lies about hidden size
    with pytest.raises(gm.ArchitectureError, match="do not match"):
        gm.load(p)
    save_file(tensors, str(p), metadata={"architecture": "something.else", "version": "9"})
    with pytest.raises(gm.ArchitectureError, match="something.else"):
        gm.load(p)


def test_strided_pool_equals_maxpool():
    x = torch.randn(2, 20, 96, 96)
    assert torch.equal(gm.StridedMaxPool(5)(x), torch.nn.functional.max_pool2d(x, 5))
    assert gm.StridedMaxPool(5)(torch.randn(1, 50, 16, 16)).shape == (1, 50, 3, 3)

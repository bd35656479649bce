import io

import pytest
import torch

from msxfer.model import FlowConfig


@pytest.mark.parametrize(
    "bad, shown",
    [
        (dict(channels=0), "channels=0"),
        (dict(channels=True), "channels=True"),
        (dict(cond_channels=-1), "cond_channels=-1"),
        (dict(steps=0), "steps=0"),
        (dict(width=0), "width=0"),
        (dict(heads=0), "heads=0"),
        (dict(layers=-2), "layers=-2"),
        (dict(ff=2.5), "ff=2.5"),
        (dict(band=0), "band=0"),
        (dict(width=64, heads=3), "heads=3"),
        (dict(coupling="lstm"), "'lstm'"),
        (dict(temporal="linear"), "'linear'"),
        (dict(dropout=1.5), "dropout=1.5"),
        (dict(actnorm_min_std=0.0), "actnorm_min_std=0.0"),
    ],
)
def test_validation_names_the_bad_value(bad, shown):
    kw = dict(channels=124, cond_channels=4)
    kw.update(bad)
    with pytest.raises(ValueError) as info:
        FlowConfig(**kw)
    assert shown in str(info.value)


def test_dict_round_trip_with_plain_types():
    cfg = FlowConfig(channels=124, cond_channels=4, steps=3, coupling="conv", temporal="squeeze")
    d = cfg.to_dict()
    assert all(type(v) in (int, float, str) for v in d.values())
    assert FlowConfig.from_dict(d) == cfg
    buf = io.BytesIO()
    torch.save({"config": d}, buf)
    buf.seek(0)
    assert FlowConfig.from_dict(torch.load(buf, weights_only=True)["config"]) == cfg


def test_from_dict_refuses_unknown_keys():
    d = FlowConfig(channels=8, cond_channels=1).to_dict() | {"heights": 3}
    with pytest.raises(ValueError, match="heights"):
        FlowConfig.from_dict(d)


def test_flow_sizes_follow_the_temporal_op():
    assert FlowConfig(channels=10, cond_channels=3).flow_channels == 10
    squeezed = FlowConfig(channels=10, cond_channels=3, temporal="squeeze")
    assert (squeezed.flow_channels, squeezed.flow_cond_channels) == (20, 6)

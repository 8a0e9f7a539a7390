"""tgn_ros.model.precision: the map encoder's run-time precision on eager, scripted and saved
models; bfloat16 stays close to float32 and float32 is restored exactly."""
import pytest
import torch

from test_model import make_inputs, small
from tgn_ros.model import precision
from tgn_ros.model.registry import build_model

pytestmark = [pytest.mark.filterwarnings(f"ignore:`torch.jit.{f}` is deprecated:DeprecationWarning")
              for f in ("script", "save", "load")]


def test_resolve():
    assert precision.resolve("float32") == "float32"
    assert precision.resolve("bfloat16") == "bfloat16"
    assert precision.resolve("auto") == ("bfloat16" if precision.native_bf16() else "float32")
    with pytest.raises(ValueError, match="precision"):
        precision.resolve("float16")


@pytest.mark.parametrize("name", ["tgn", "rasternet", "spagnn"])
def test_bfloat16_close_to_float32_and_switch_back(name, tmp_path):
    torch.manual_seed(0)
    cfg = small(name)
    model = build_model(cfg).eval()
    path = tmp_path / "m.pt"
    torch.jit.save(torch.jit.script(model), str(path))
    x = make_inputs(4, 2, True, channels=cfg.raster_channels)
    for module in (model, torch.jit.load(str(path))):
        with torch.no_grad():
            ref = module(**x)
            assert precision.set_map_encoder_precision(module, "bfloat16") == "bfloat16"
            low = module(**x)
            assert precision.set_map_encoder_precision(module, "float32") == "float32"
            back = module(**x)
        assert not torch.equal(low["traj"], ref["traj"])  # it really ran in bfloat16
        for k in ref:
            torch.testing.assert_close(low[k], ref[k], rtol=0.05, atol=0.05)
            assert torch.equal(back[k], ref[k])


def test_training_mode_ignores_bfloat16():
    torch.manual_seed(0)
    model = build_model(small()).train()
    x = make_inputs(3, 1, True)
    precision.set_map_encoder_precision(model, "float32")
    torch.manual_seed(1)
    ref = model.encoder.map(x["rasters"])
    precision.set_map_encoder_precision(model, "bfloat16")
    torch.manual_seed(1)
    assert torch.equal(model.encoder.map(x["rasters"]), ref)


def test_models_without_the_setting_stay_float32():
    cv = build_model(small("constvel"))
    assert precision.set_map_encoder_precision(cv, "bfloat16") == "float32"

    class OldExport(torch.nn.Module):  # a map encoder from before the setting existed
        def __init__(self):
            super().__init__()
            self.encoder = torch.nn.Module()
            self.encoder.map = torch.nn.Identity()

    assert precision.set_map_encoder_precision(OldExport(), "bfloat16") == "float32"

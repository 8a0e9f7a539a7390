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


# bfloat16 keeps 8 significant bits (one rounding: <= 2^-9 = 0.2 % relative); MapEncoder documents
# its CNN features as ~0.3 % (of their mean magnitude) off float32.  The bounds: at most 1 % (3x
# the documented figure; these small random models measure 0.4-0.7 %) and at least 0.1 %, twice
# float16's rounding (2^-11 = 0.05 %): a CNN left in float32 (or run in float16) fails it.
BF16_FEATURE_ERROR = (1e-3, 1e-2)
# every later layer runs in float32 on those features: no output may move by more than the
# features' bound, 1 % of its largest magnitude (measured: below 1e-5 of it)
BF16_OUTPUT_ERROR = 1e-2


def _relative_error(low, ref):
    """Mean |low - ref| over mean |ref| (the documented measure)."""
    return float((low - ref).abs().mean() / ref.abs().mean())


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
            ref, ref_feats = module(**x), module.encoder.map._encode(x["rasters"])
            assert precision.set_map_encoder_precision(module, "bfloat16") == "bfloat16"
            low, low_feats = module(**x), module.encoder.map._encode(x["rasters"])
            assert precision.set_map_encoder_precision(module, "float32") == "float32"
            back = module(**x)
        assert low_feats.dtype == torch.float32  # the linear layer gets float32 features
        err = _relative_error(low_feats, ref_feats)
        assert BF16_FEATURE_ERROR[0] <= err <= BF16_FEATURE_ERROR[1], f"CNN features off by {err:.2%}"
        assert not torch.equal(low["traj"], ref["traj"])  # the difference reaches the outputs
        for k in ref:
            bound = BF16_OUTPUT_ERROR * float(ref[k].abs().max())
            assert float((low[k] - ref[k]).abs().max()) <= bound, k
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

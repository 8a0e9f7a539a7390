"""A tiny training set and training config shared by the training tests (tests only)."""
import json

from tgn_ros.config import PipelineConfig, RasterSpec
from tgn_ros.jobs.build_dataset import build
from tgn_ros.jobs.train import TrainConfig


def tiny_train_dataset(ci_bag, out):
    """The ci bag's samples as both a train and a val split in ``out`` (real splits are by network)."""
    build([str(ci_bag)], str(out), PipelineConfig(raster=RasterSpec(resolution=2.0)), stride=1.0,
          workers=1, progress=False)
    path = out / "manifest.json"
    m = json.loads(path.read_text())
    e = m["scenarios"][0]
    m["scenarios"] = [dict(e, split="train"), dict(e, split="val")]
    path.write_text(json.dumps(m))
    return out


def tiny_train_config(data, out, **kw) -> TrainConfig:
    """Two epochs of a 16-wide model on 8 samples, seed 3; ``kw`` overrides fields."""
    base = dict(data=str(data), out=str(out), epochs=2, batch_scenes=4, workers=0, hidden=16,
                max_train_samples=8, max_val_samples=4, threads=1, seed=3)
    base.update(kw)
    return TrainConfig(**base)

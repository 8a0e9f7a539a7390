"""The stage log of a ``tgn adapt`` run (``OUT/stages.json``): what the run was asked, which
stages finished and how long each took, so that running the same command again skips what is
complete and goes on where it stopped.

``StageLog.open(out, settings)`` reads the log; a log made with other ``settings`` (the
recordings and their split, the initial model, the recipe, the seed) is an ``AdaptInputError``
naming the settings that differ (a run must not continue on other inputs: use another ``--out``).
``done(stage)`` / ``finish(stage, seconds, **facts)`` read and record a stage; ``forget(*stages)``
drops stages made from an output that a stage run since has replaced; every write is atomic.
"""
from __future__ import annotations

import json
import os
from typing import Dict, Optional

from .recordings import AdaptInputError

STAGES_FILE = "stages.json"


class StageLog:
    """Finished stages of one run folder (module docstring)."""

    def __init__(self, out: str, settings: Dict[str, object], stages: Optional[Dict[str, Dict]] = None):
        self.out = out
        self.settings = settings
        self.stages: Dict[str, Dict] = dict(stages or {})

    @classmethod
    def open(cls, out: str, settings: Dict[str, object]) -> "StageLog":
        path = os.path.join(out, STAGES_FILE)
        if not os.path.isfile(path):
            log = cls(out, settings)
            log._save()
            return log
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
        old = doc.get("settings", {})
        settings = json.loads(json.dumps(settings))  # as it reads back (tuples -> lists)
        differ = sorted(k for k in set(old) | set(settings) if old.get(k) != settings.get(k))
        if differ:
            raise AdaptInputError(f"{out} holds a run with other settings ({', '.join(differ)}); run the same "
                                  "command to resume it, or give another --out")
        return cls(out, settings, doc.get("stages"))

    def done(self, stage: str) -> bool:
        return bool(self.stages.get(stage, {}).get("done"))

    def facts(self, stage: str) -> Dict[str, object]:
        return dict(self.stages.get(stage, {}))

    def finish(self, stage: str, seconds: float, **facts) -> None:
        self.stages[stage] = dict(facts, done=True, seconds=round(float(seconds), 1))
        self._save()

    def forget(self, *stages: str) -> None:
        """Drop ``stages`` (they run again): their inputs were made anew."""
        if any(s in self.stages for s in stages):
            for s in stages:
                self.stages.pop(s, None)
            self._save()

    def _save(self) -> None:
        os.makedirs(self.out, exist_ok=True)
        path = os.path.join(self.out, STAGES_FILE)
        with open(path + ".tmp", "w", encoding="utf-8") as f:
            json.dump({"settings": self.settings, "stages": self.stages}, f, indent=1)
        os.replace(path + ".tmp", path)

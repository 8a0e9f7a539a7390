"""Importers of real recordings and maps (``tgn import``): Lanelet2 and OpenDRIVE maps,
INTERACTION-format track CSV, SAE J2735 signal phases, CommonRoad scenarios -> the project's map
format and input bags."""

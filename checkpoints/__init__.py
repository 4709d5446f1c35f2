"""The shipped checkpoints (TARGO-Net lite, GIGA, VGN), installed with the package as its data."""

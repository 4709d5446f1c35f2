"""The networks (TARGO-Net with its shape completion, GIGA, VGN) as torch modules, and their checkpoint files.
No simulator, no planning: the planners and the trainer build on them."""

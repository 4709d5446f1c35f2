"""The shared vocabulary every layer may use: errors, rigid-transform geometry, the cell type, occlusion levels.
Imports nothing else of targo."""

"""DGN for dynamic network bridging: model, replay, training, export (see training/README.md)."""

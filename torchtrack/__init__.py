"""torchtrack."""

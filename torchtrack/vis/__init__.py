"""Visualisation: model overlays on camera images and image grids."""
from torchtrack.vis.overlay import draw_overlay, image_grid, overlay, save_image_grid, save_overlay

__all__ = ["draw_overlay", "image_grid", "overlay", "save_image_grid", "save_overlay"]

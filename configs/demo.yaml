# The built-in demo (`python -m torchtrack.run` with no --data): render 20 frames of the
# built-in walk with the 4-camera default rig at 320x240, initialise automatically and track
# with the paper's HPSO. Equivalent to the defaults; spelled out as a starting point.
algo: hpso
optim:
  particles: 10
  inertia_c: 60
out: runs/demo
overlays: 3
tracker:
  init: auto
  seed: 0
demo:
  motion: builtin:walk
  frames: 20
  views: 4
  size: [320, 240]
  seed: 0
  cache: ~/.cache/torchtrack/demo

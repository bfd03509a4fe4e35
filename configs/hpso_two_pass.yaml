# HPSO as `python -m torchtrack.run --algo hpso` tracks by default: the paper's 12 hierarchy steps
# and 10 particles per swarm, the whole hierarchy run twice a frame with 30 iterations a step
# (inertia schedule C = 30), i.e. the paper's 10 x 60 x 12 = 7200 evaluations per frame, with the
# position and orientation searched again after the limbs. configs/hpso.yaml is the paper's one pass.
algo: hpso
optim:
  particles: 10
  inertia_a: 2.0
  inertia_c: 30
  passes: 2
  w_min: 0.1
  mode: sequential

# HPSO with torchtrack's parallel branches: the limbs' groups searched together in 5 stages
# (PARALLEL_STAGES) instead of 12 sequential steps; the same 7200 evaluations per frame.
algo: hpso
optim:
  particles: 10
  inertia_a: 2.0
  inertia_c: 60
  passes: 1
  w_min: 0.1
  mode: parallel

# HPSO as in the paper (John, Ivekovic, Trucco 2009): 10 particles per swarm, inertia schedule
# w_k = A exp(-k ln(10 A) / C) with A = 2, C = 60 down to w_min = 0.1, i.e. 60 iterations in each
# of the 12 hierarchy steps: 10 x 60 x 12 = 7200 likelihood evaluations per frame, one pass.
# (`--algo hpso` without this file tracks with three passes of 20 iterations, the same 7200
# evaluations: see torchtrack.optim.HPSO_TRACKING and the README.)
algo: hpso
optim:
  particles: 10
  inertia_a: 2.0
  inertia_c: 60
  passes: 1
  w_min: 0.1
  mode: sequential

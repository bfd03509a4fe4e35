# Particle filter, the paper's Setup B: 3000 particles per frame.
algo: pf
optim:
  particles: 3000

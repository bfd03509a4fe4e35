# Annealed particle filter, the paper's Setup A: 1440 particles x 5 layers = 7200 evaluations.
algo: apf
optim:
  particles: 1440
  layers: 5

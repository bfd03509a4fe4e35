# Annealed particle filter, the paper's Setup B: 600 particles x 5 layers = 3000 evaluations.
algo: apf
optim:
  particles: 600
  layers: 5

# Particle filter, the paper's Setup A: 7200 particles (HPSO's budget per frame).
# The motion noise defaults to the sequence's pose std (or the framework's default std).
algo: pf
optim:
  particles: 7200

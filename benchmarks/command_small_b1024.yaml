# One short GPU lease: the shipped small recipe (command-small) at batch 1024 instead of 64, with a warm-up and a
# learning rate raised for the larger batch; Φ's scan unrolled 4 control steps. DynaFlow and SA-Rollout both use it.
preset: command-small
batch_size: 1024
steps: 8000
learning_rate: 5.0e-4
warmup_steps: 200
log_every: 50
checkpoint_every: 500
phi_unroll: 4

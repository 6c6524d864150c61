# The shipped recipe with a discounted horizon: state k's loss weighted 0.85^k (mean 1), so the first actions,
# the ones a 25 Hz controller executes, are trained mostly by the first states rather than through the
# rollout's later, chaotic ones.
preset: command-small
time_weights: [2.592, 2.204, 1.873, 1.592, 1.353, 1.15, 0.978, 0.831, 0.706, 0.6, 0.51, 0.434, 0.369, 0.313, 0.266, 0.226]

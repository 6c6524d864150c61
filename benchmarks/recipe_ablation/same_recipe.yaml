# Control row of the recipe ablation (docs/training.md): the shipped recipe, unchanged.
preset: command-small

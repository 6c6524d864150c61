# The shipped recipe, trained only on windows whose command and gait hold until their last action
# (docs/training.md, "Windows that cross a command change").
preset: command-small
constant_command_windows: true

"""The composition layer (Drake's hardware_sim pattern): the typed scenario, the one station/diagram builder,
the runner with its plots and summary, and the `dynaflow run` / `dynaflow diagram` commands."""

"""The app layer: the `fleet` command (cli/), the local closed loop (demo/) and the paper's
experiment (experiment/), wiring the components together. Nothing below imports it."""

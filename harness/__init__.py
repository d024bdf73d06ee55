"""The harness: the one train/eval loop, its trainers, the run directory, checkpoints, sweeps and the
backends that execute them. Imports agents/, envs/ and protocols/; never replications/ or replicate/."""

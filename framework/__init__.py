"""dcvla framework: registry, experiment files, data, training, CLI."""

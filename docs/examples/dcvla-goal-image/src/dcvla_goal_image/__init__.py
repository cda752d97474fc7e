"""Example dcvla method plugin: ``goal_image`` (see README.md)."""

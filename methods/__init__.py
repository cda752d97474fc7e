"""Built-in method plugins, imported explicitly (third-party ones: ``dcvla.methods`` entry points)."""

from methods import no_demo, seetraceact, uniskill, vid2robot, vivla

__all__ = ["no_demo", "seetraceact", "uniskill", "vid2robot", "vivla"]

"""Perception (paper §V): depth camera, point-cloud filtering, obstacles."""

from .spheres import LinkSpheres, link_spheres

__all__ = ["LinkSpheres", "link_spheres"]

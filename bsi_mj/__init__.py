"""bsi-mj: MuJoCo testbed for Brain-Swarm Interfaces."""
import os

# Rendering is headless by default; must be set before mujoco's renderer is imported.
os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"

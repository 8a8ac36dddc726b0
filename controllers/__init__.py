"""Swarm control laws shared by the simulator and the hardware loop (numpy and scipy only; never mujoco)."""

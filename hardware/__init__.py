"""Real-robot link: NatNet poses, m3pi commands over XBee, trial runner (never mujoco)."""

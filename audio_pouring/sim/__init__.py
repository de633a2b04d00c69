"""A pouring-sound simulator: flow and level dynamics, acoustics, synthesis."""

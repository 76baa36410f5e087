"""Step 3 of GaLa: the planner that turns task text, frames and G_k into a plan."""

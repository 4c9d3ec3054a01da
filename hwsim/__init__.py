"""Hardware simulator: virtual Micro-Modems on pseudo-terminals and a ray-traced acoustic channel (to come)."""

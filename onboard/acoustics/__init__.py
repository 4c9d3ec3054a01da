"""The acoustic core: sound speed equations, Virtual Ocean EOF profiles, the ray tracer and group velocity."""

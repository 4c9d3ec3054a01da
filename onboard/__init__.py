"""Onboard software: the acoustic core (sound speed, Virtual Ocean profiles, ray tracer, group velocity).

The vehicle runs this package; topside and hwsim import it so that vehicle and topside compute the same
sound speed. It never imports topside, hwsim or any plotting library.
"""

"""Hardware simulator: virtual WHOI Micro-Modem 2s on pseudo-terminals, joined by a ray-traced acoustic channel
that fails as a real one does, with a ground-truth file to score against.

    from hwsim import Simulator, load_scenario
    sim = Simulator(load_scenario("firmware_configs/scenarios/icex20.toml"), speed=10.0, truth_path="truth.jsonl")
    sim.start(); ...; sim.stop(); sim.close()

`vo hwsim` is the command line (cli.py, in vocli.py's table); the truth format is documented in truth.py, the emulated firmware in
modem.py, the channel in channel.py, fading.py and receiver.py, the calibration in calibrate.py.
"""

from .errors import HwsimError, ScenarioError
from .receiver import FATES
from .scenario import Scenario, load_scenario
from .sim import Simulator
from .truth import TruthWriter, read_truth

__all__ = ["Simulator", "Scenario", "load_scenario", "read_truth", "TruthWriter", "FATES", "HwsimError", "ScenarioError"]

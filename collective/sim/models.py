"""Sensor and motion models: the SRF08, the CMPS03 and slipping treads, each switchable.

``none`` makes every reading exact and every motion perfect; ``realistic`` follows the
parts' data sheets and the thesis's experience: whole-inch sonar ranges with Gaussian
noise growing with range and occasional zero misreads, a compass about 5 degrees off,
treads that slip and need extra drive pulses, and robots that stop a little off the
middle of a cell; the SRF08 light sensors read a few units apart from each other
(each photocell's own bias, a property of the robot, the same in every run), with
Gaussian noise, and now and then a glint: a reading whose noise draw passes
``light_glint_z`` standard deviations jumps as if a target stood on the robot's cell.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class NoiseModel:
    """Every noise source of the simulator, in the units of the real parts."""

    sonar_sd_inches: float = 0.0      # constant part of the range noise
    sonar_sd_fraction: float = 0.0    # part growing with range
    sonar_zero_p: float = 0.0         # chance a ping reads 0 (the thesis's misreads)
    compass_sd_degrees: float = 0.0
    slip_p: float = 0.0               # chance a drive or turn pulse falls short
    stop_error_inches: float = 0.0    # how far off the cell's middle a robot may stop
    light_sd: float = 0.0
    light_bias_sd: float = 0.0        # spread of the photocells' fixed biases
    light_glint_z: float = 0.0        # a light noise draw beyond this many sd is a glint (0: none)


NOISE: dict[str, NoiseModel] = {
    "none": NoiseModel(),
    "realistic": NoiseModel(sonar_sd_inches=0.7, sonar_sd_fraction=0.01, sonar_zero_p=0.03,
                            compass_sd_degrees=2.5, slip_p=0.15, stop_error_inches=2.0, light_sd=3.0,
                            light_bias_sd=4.0, light_glint_z=3.0),
}

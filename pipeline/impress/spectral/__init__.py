"""spectral: frequency-domain interpolation and extrapolation of approximately periodic motions.

    spec = analyze(motion, cycles=3)              # once per input: cycles, channels, spectra
    result = synthesize(std_spec, [(sad_spec, 0.5)], cycles=3)   # any weights, any number of inputs
    result.motion, result.info                    # a Motion, and how it was made (ImpressionAPI fields)
    blend(standard_motion, [(sad_motion, 0.5)])   # analyze + synthesize in one call

Modules: cycles (period detection and range selection), channels (rotations as smooth channels),
spectra (per-cycle phase grid and FFT: the picklable Spectrum), synthesis (the weighted blend),
limits (joint-limit clamping).
"""

from impress.spectral.cycles import CycleSelection, select_cycles
from impress.spectral.spectra import Spectrum, analyze
from impress.spectral.synthesis import WEIGHT_LIMIT, BlendResult, blend, synthesize, time_shift

__all__ = [
    "WEIGHT_LIMIT",
    "BlendResult",
    "CycleSelection",
    "Spectrum",
    "analyze",
    "blend",
    "select_cycles",
    "synthesize",
    "time_shift",
]

"""
The ``bench.*`` section of the schema: the simulated characterisation test bed.

The test bed itself is :mod:`scp_ros.characterize`; this section is kept apart from it so that
loading the schema, which every node does at start-up, does not import the test bed and its scipy
solvers.
"""
from .params import register, Spec

BENCH = [
    Spec('bench.rate_hz', float, 10.0, 'sample rate of the simulated characterisation bench',
         'Hz', 1.0, 1000.0),
    Spec('bench.length_m', float, 0.105, 'unstretched bundle length (strain reference)', 'm',
         1e-3, 10.0),
    Spec('bench.cubic', float, 1.3e4,
         'cubic force-strain term k3 of the bench bundle (F += k3 x^3)', 'N/m^3', -1e9, 1e9),
    Spec('bench.load_kg', float, 1.9, 'mass lifted in the dynamic test', 'kg', 1e-3, 100.0),
    Spec('bench.isometric_strain', float, 0.02, 'fixed strain of the isometric test', '',
         0.0, 1.0),
    Spec('bench.temperature_variation_c', float, 2.0,
         'peak variation of a held temperature (isothermal)', 'degC', 0.0, 20.0),
    Spec('bench.force_noise_n', float, 0.01, 'load-cell noise (standard deviation)', 'N',
         0.0, 100.0),
    Spec('bench.displacement_noise_m', float, 5e-6,
         'displacement-sensor noise (standard deviation)', 'm', 0.0, 1.0),
    Spec('bench.ambient_noise_c', float, 0.05, 'room-thermometer noise of the ambient_c column',
         'degC', 0.0, 10.0),
]
register(BENCH)

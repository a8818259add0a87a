"""Work built from many runs: the paper's experiments, ideal-against-physical
comparisons, the benchmark, sweeps and the controllers' flight checks.
Imports `outputs` and below."""

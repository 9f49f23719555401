"""The paper's studies: the simulated experiment and its Monte Carlo, the earlier methods the
paper criticises, the reproduction."""

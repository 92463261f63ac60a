"""Reports written from measured runs: the reproduction of the paper."""

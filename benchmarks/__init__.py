"""Benchmarks: speed scripts and paper-figure reproductions (each has ``main(argv)``)."""

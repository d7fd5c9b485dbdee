"""Harnesses, not library: the measurement programs behind ``jaxgran bench`` (speed and
memory) and ``jaxgran accuracy`` (error against cost).  They use the library's public API
and are imported only by those commands, the benchmarks and the tests."""

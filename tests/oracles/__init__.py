"""Independent references the tests (and benchmarks) check the product against."""

# Convenience targets. Benchmarks are not tests: `make bench` runs them and prints their figures.
.PHONY: setup test bench study
setup:
	scripts/setup
test:
	scripts/test
bench:
	scripts/bench
study:
	scripts/usscan study

"""The benchmarks of lerobot-chronos, each run from the repository root as ``python -m benchmarks.<name>``
(benchmarks/README.md lists them); ``common`` holds what the CPU measurements share."""

"""The paper's benchmarks: agents (`agents`), episode accounting (`benchmark`), result tables and figures."""

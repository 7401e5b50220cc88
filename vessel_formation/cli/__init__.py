"""The command-line tools: thin CLIs over the core and the bags. None imports the nodes
(test/test_lint.py); node-graph runs go through ``scripts/run_formation.sh`` and node-side
probes through their own processes."""

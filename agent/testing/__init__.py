"""The agent's test tools, what the tests and the benches share: ``serve_process`` (``python -m agent.serve`` as a
child process), ``lockstep`` (the flight code's decisions beside the environment's). Imported by tests and benches
only; nothing in ``agent`` outside this package imports it."""

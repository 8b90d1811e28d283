"""The episode: the paper's experiment loop (`loop`), its config (`config`), the runner
that records it into a run folder (`runner.run_episode`)."""

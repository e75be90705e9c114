"""Held-out evaluation of a policy: the validator (episodes on the val / test scene streams and their tables),
the one report writer (evaluate.write_evaluation, for a run's final test and mjx-cdpr-eval alike), the report's
markdown and the paper's Table 1 (report), the paper's Figure 1 (figure)."""

"""The command lines: each module parses its arguments and calls the library (train.run, train.eval,
train.bench); common.py holds what they share (the one-line errors, the compile cache)."""

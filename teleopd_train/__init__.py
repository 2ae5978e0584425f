"""Offline training and scoring of the shipped models: datasets, training loops, calibration fits, scores.

Used by tools/ and the tests, never by the daemon (which loads only the shipped weights). It needs the
`tools` extra (tqdm); `teleopd` itself never imports this package.
"""

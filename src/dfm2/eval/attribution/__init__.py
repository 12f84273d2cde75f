"""The cause-attribution study: `dfm2 attribution` (dataset of recorded events,
reasoners scored against the truth).
"""

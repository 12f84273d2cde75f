"""The warehouse drone study: `dfm2 demo` (two-fan mission) and `dfm2 bench` (Table
III, six methods).
"""

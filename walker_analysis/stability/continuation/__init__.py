"""Following the gait while one parameter moves (thesis 5.2), and getting onto a walker's gait from a
neighbour's: ``follow``.
"""

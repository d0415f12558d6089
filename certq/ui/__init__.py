"""Stage 10, the user's side: the command line, the progress bar, and gymnasium wrappers.

Uses: the public names of certq and the stages' own packages.
"""

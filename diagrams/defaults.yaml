# Every field at its schema default (stereo_vs/scenario.py). This scenario must always build
# and run; CI runs it for 0.1 s through the CLI's override path.
name: defaults
description: Every field at its default; must always build and run.

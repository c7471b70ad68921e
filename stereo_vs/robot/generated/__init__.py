"""Generated code (do not edit): the eq. (17) regressor, see stereo_vs/robot/regressor.py."""

"""stereo-vs: uncalibrated 3D stereo image-based dynamic visual servoing on Drake.

Folders by paper section: ``vision`` (Section II), ``control`` (Section III),
``constraints`` (Section IV), ``robot`` (the TX90 model and its regressor),
``systems`` (the Drake LeafSystems, thin shells over the math).
"""

__version__ = "0.1.0"

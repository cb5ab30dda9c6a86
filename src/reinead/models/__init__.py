"""Models: backbones (frozen feature extractors) and the Rein-EAD active defender."""

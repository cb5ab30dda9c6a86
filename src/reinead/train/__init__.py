"""Training: backbone pre-training, OAPA, the offline and online phases of Rein-EAD."""

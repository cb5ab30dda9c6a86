"""Defenses behind one interface: given scenes with patches, look (and perhaps move), then predict."""

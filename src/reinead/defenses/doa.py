"""DOA (Wu et al. 2020), the adversarial-training baseline of the paper (DOA-dagger in its tables)."""

from __future__ import annotations

from reinead.defenses.base import Undefended


class DOA(Undefended):
    """The undefended single-view pipeline on the backbone DOA fine-tuned against rectangular
    occlusion attacks (`reinead.train.doa.train_doa`); construct it with that backbone.

    The defense lives entirely in the weights: there is no purification, so `preprocess` is the
    identity, and the adaptive attack on DOA is the plain white-box attack on its backbone.
    """

    name = "doa"

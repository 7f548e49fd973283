"""The bottom layer: atomic I/O, provenance, the model cache, checkpoints, figure style, locks, CPU facts.

Every other package (``grasp``, ``sr``, ``robot``, ``report``, ``runner``) may import it; it imports none of them.
"""

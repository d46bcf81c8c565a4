"""Measurements of strasnet itself (not of the method's accuracy): ``python -m strasnet.bench.speed``.

The paper claims real time (about 30 ms per image on one V100); these modules say how fast psi and
the renderers are on the machine at hand, in a report that names that machine.
"""

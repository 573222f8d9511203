"""The run drivers: fluid-only (fluid.py), structure-only (structure.py) and coupled runs
(coupled.py), and the three-process launcher (launch.py).
"""

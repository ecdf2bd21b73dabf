"""The synthetic-cube benchmark of the rotation-representation paper, rebuilt.

A CPU renderer of the paper's five-box object (:mod:`synthetic.render`), its five
datasets (:mod:`synthetic.datasets`, :mod:`synthetic.generate`) and the runner that
trains and compares the head/loss configurations (:mod:`synthetic.runner`). Run as
``python -m synthetic``. Nothing heavy is imported here.
"""

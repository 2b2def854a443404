"""
``orient-traj gui``: the paper's interface as a local web page (an optional extra).

Three views on one page: Design (plan a case, every method on the unit sphere, the moving
frame played), Bags (recorded runs read back) and Live (a running node watched and driven).
The core, the node and the bag tools never import this package.
"""

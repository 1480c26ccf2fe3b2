"""Experiments: Monte-Carlo sweeps over a grid (``sweep``); the paper's reproduction lives beside
it.

Submodules are imported on use (``from secest.experiments import sweep``) so that importing the
package costs nothing.
"""

"""CNN stages of the paper (§3.1–3.2, appendix A/B): training, export and Python inference.

``suitcap.cnn.cornerdet`` holds CornerdetNet as a fully convolutional module and its
post-processing, ``suitcap.cnn.data`` the studio-derived training data (appendix B.1/B.2),
``suitcap.cnn.train_cornerdet`` the seeded training command. See docs/cnn.md.
"""

__all__ = ["cornerdet", "data", "train_cornerdet"]

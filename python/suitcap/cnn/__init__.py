"""CNN stages of the paper (§3.1–3.2, appendix A/B): training, export and Python inference.

``suitcap.cnn.cornerdet`` holds CornerdetNet as a fully convolutional module and its
post-processing, ``suitcap.cnn.data`` the studio-derived training data (appendix B.1/B.2),
``suitcap.cnn.train_cornerdet`` the seeded training command; ``suitcap.cnn.quadnets`` holds
RejectorNet and RecogNet and the quad classifier's decision rule, ``suitcap.cnn.quaddata`` their
training data (run-time candidates, synthetic squares), ``suitcap.cnn.train_quadnets`` their
training command; ``suitcap.cnn.annotations`` the human annotation format and its importers.
See docs/cnn.md and docs/annotation-format.md.
"""

__all__ = ["annotations", "cornerdet", "data", "quaddata", "quadnets", "train_cornerdet", "train_quadnets"]

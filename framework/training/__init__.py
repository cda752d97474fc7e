"""Training: the loop (``loop.train``), the training-data builder, pretraining, sampler and LR schedule.

Import-light: importing the package loads nothing; import the modules (``framework.training.loop``, ...).
"""

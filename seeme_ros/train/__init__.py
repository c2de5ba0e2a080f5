"""Training of the two stages (``seeme-train``): the motion VAE, then the latent denoiser on the frozen VAE.

``config`` (the train config dataclasses, config/train/*.yaml), ``objectives`` (the losses, one ``nn.Module`` per
stage), ``validation`` (validation metrics while training, scored with ``eval.scoring.score_window`` under the
``conditions`` table) and ``loop`` (``train(cfg, ...)``: model, data, optimiser, logging, checkpoints, resume,
DistributedDataParallel; a stage is a ``loop.Stage`` registered in ``loop.STAGES``). ``cli/train.py`` only parses the
command line. No ROS.
"""

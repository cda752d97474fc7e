"""The data layer: LeRobotDataset v3.0 reading and writing, statistics, normalization, training samples.

Modules (import them directly; this package imports nothing heavy on its own):

- :mod:`framework.data.lerobot_v3`: :class:`~framework.data.lerobot_v3.LeRobotV3Dataset`, the reader.
- :mod:`framework.data.meta`: the ``meta/`` parsers and episode records.
- :mod:`framework.data.writer`: :class:`~framework.data.writer.LeRobotV3Writer`, the atomic writer.
- :mod:`framework.data.video`: PyAV mp4 decoding at timestamps and encoding.
- :mod:`framework.data.images`: PNG encoding/decoding of images stored in parquet.
- :mod:`framework.data.stats`: lerobot-style feature statistics and their aggregation.
- :mod:`framework.data.normalize`: :class:`~framework.data.normalize.Normalizer`.
- :mod:`framework.data.samples`: :class:`~framework.data.samples.TrainingSamples`, the torch Dataset.
- :mod:`framework.data.loader`: ``collate`` and ``make_dataloader``.
- :mod:`framework.data.synthetic.world`: the procedural world, calibrated cameras and the numpy rasterizer.
- :mod:`framework.data.synthetic`: the procedural tabletop dataset (with paired demos).
- :mod:`framework.data.info`: ``dataset_summary`` behind ``dcvla data info``.

See ``framework/data/README.md`` for the on-disk layout and the extensions (camera calibration, pairing).
"""

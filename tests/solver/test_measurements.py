"""solver.measurements: AngleMeasurements' channel means."""

import numpy as np

from solver.measurements import AngleMeasurements


def test_channel_means_give_each_channel_once_at_the_mean_of_its_angles():
    m = AngleMeasurements(station=[5, 0, 5, 0, 5, 0, 0],
                          sensor=[3, 3, 3, 7, 3, 3, 3],
                          axis=[1, 0, 1, 0, 0, 0, 1],
                          angle=[0.30, 0.10, 0.32, -0.2, 0.5, 0.14, np.nan])
    c = m.channel_means()
    got = sorted(zip(c.station.tolist(), c.axis.tolist(), c.sensor.tolist(), c.angle.tolist()))
    assert [g[:3] for g in got] == [(0, 0, 3), (0, 0, 7), (5, 0, 3), (5, 1, 3)]  # NaN's channel (0, 1, 3) is left out
    assert np.allclose([g[3] for g in got], [0.12, -0.2, 0.5, 0.31], rtol=0, atol=1e-15)
    assert len(AngleMeasurements.empty().channel_means()) == 0
    assert len(AngleMeasurements([1], [2], [0], [np.nan]).channel_means()) == 0

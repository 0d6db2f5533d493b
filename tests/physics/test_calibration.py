"""The calibration report: percentile tables of the water draws and the fitted beta_D shape."""
import numpy as np

from marvo.physics.calibration import draw_percentiles, main


def test_percentiles_are_ordered_per_channel():
    table = draw_percentiles(200, 1)
    assert set(table) == {"beta_D at 2 m", "beta_D at 7 m", "beta_D at 12 m", "beta_B", "B_inf"}
    for values in table.values():
        assert values.shape == (3, 3) and np.all(np.diff(values, axis=0) >= 0)


def test_report_prints_the_three_tables(capsys):
    assert main(["50", "2"]) == 0
    out = capsys.readouterr().out
    assert "| beta_D at 2 m | R |" in out and "| 9C |" in out
    assert "| R | 1.156 | -0.3892 | 0.07917 | 0.61 / 0.155 / 0.09 |" in out

from marvo.eval.demo import demo_report


def test_the_demo_report_names_the_front_end_that_ran_and_its_errors():
    summary = {"matcher": "marvo", "frames": 3,
               "metrics": {"ate_se3_m": 0.02453, "ate_pct_of_path": 0.2641, "path_length_m": 9.289}}
    text = demo_report(20.0, 0, summary, {"simulate_s": 13.9, "odometry_s": 11.4}, "contact_sheet.png")
    assert "Front end: marvo." in text and "orb" not in text
    assert "| ate_se3_m | 0.02453 |" in text and "odometry 11.4 s" in text
    orb = demo_report(20.0, 0, dict(summary, matcher="orb"), {"simulate_s": 1.0, "odometry_s": 2.0}, "s.png")
    assert "Front end: orb." in orb

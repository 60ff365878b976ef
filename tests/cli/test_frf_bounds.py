"""Issue 24, item 6: `frf --records` is bounded before anything is measured."""

from hydromodal.cli import main


def test_frf_records_are_bounded(capsys):
    for argv in (["--records", "1000000"], ["--records", "0"], ["--records", "1_0"],
                 ["--records", "100", "--record-s", "600"]):
        try:
            code = main(["frf", *argv])
        except SystemExit as e:  # argparse's refusal
            code = e.code
        err = capsys.readouterr().err
        assert code == 2 and "Traceback" not in err, (argv, err)
        assert "[1, 100]" in err or "whole number" in err or "1800 s" in err, err

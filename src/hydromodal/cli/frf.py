"""``hydromodal frf``: FRFs of the controlled and the servo-hydraulic system (§4.2)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hydromodal.cli.common import args_config, check_plot_path, emit, integer, number
from hydromodal.cli.runtime import add_rig_options
from hydromodal.errors import InputError

#: records per frequency, and rig time of all records of one measurement [s]
MAX_RECORDS = 100
MAX_MEASURE_S = 1800.0


def cmd_frf(args: argparse.Namespace) -> int:
    """FRFs of the controlled and the servo-hydraulic system (Figs. 4.12, 4.13)."""
    from hydromodal.analysis.envelope import parse_range
    from hydromodal.tuning import characterise as ch

    check_plot_path(args.plot)
    if args.out is not None:
        from hydromodal.paths import check_output

        args.out = Path(args.out)
        check_output(args.out, "--out", suffixes=(".json",), overwrite=True)
        if args.recordings:
            raise InputError("--out writes the FRF of a measurement; not with --from")
    cfg = args_config(args)
    if args.recordings:
        if args.frequency is None:
            raise InputError("--from needs --frequency HZ (the test frequency of the records)")
        res = ch.from_recordings(args.recordings, args.frequency)
    else:
        freqs = [float(f) for f in parse_range(args.freqs)]
        total = len(freqs) * args.records * args.record_s
        if total > MAX_MEASURE_S:
            raise InputError(f"--records {args.records} x --record-s {args.record_s:g} s x "
                             f"{len(freqs)} frequencies = {total:g} s of records, more than "
                             f"{MAX_MEASURE_S:g} s (each is kept in memory)")
        if max(freqs) > cfg.limits.max_frequency_hz:
            raise InputError(f"--freqs: above limits.max_frequency_hz "
                             f"{cfg.limits.max_frequency_hz:g} Hz")
        from hydromodal.cli.runtime import make_cli_rig

        make_cli_rig(args, cfg)  # a bad --rig / channel map is refused before any motion
        res = ch.measure(cfg, freqs, args.amplitude * 1e-3, args.records, args.record_s,
                         model=args.model, rig_factory=lambda: make_cli_rig(args, cfg))
    rows = ch.compare(cfg, res["controlled"])
    sh = [{"frequency_hz": p.frequency_hz, "magnitude_db": p.magnitude_db,
           "phase_deg": p.phase_deg, "coherence": p.coherence} for p in res["servo_hydraulic"]]
    lines = ["controlled system (position / reference) vs linear closed-loop model",
             f"{'f [Hz]':>7} {'|H| [dB]':>9} {'phase':>8} {'coh':>6} {'model dB':>9} "
             f"{'model ph':>9} {'ΔdB':>7} {'Δdeg':>7}"]
    for r in rows:
        lines.append(f"{r['frequency_hz']:7.2f} {r['magnitude_db']:9.3f} {r['phase_deg']:8.2f} "
                     f"{r['coherence']:6.3f} {r['model_magnitude_db']:9.3f} "
                     f"{r['model_phase_deg']:9.2f} {r['delta_db']:7.3f} {r['delta_deg']:7.2f}")
    lines.append("servo-hydraulic system (position / valve current)")
    for r in sh:
        lines.append(f"{r['frequency_hz']:7.2f} {r['magnitude_db']:9.3f} {r['phase_deg']:8.2f} "
                     f"{r['coherence']:6.3f}")
    out = {"controlled": rows, "servo_hydraulic": sh, "load_mass_kg": cfg.load.mass_kg}
    if not args.recordings:  # what `calibrate` needs to run the same tests on a twin
        out["amplitude_mm"] = args.amplitude
        out["config"] = cfg.to_toml()
    if args.out:
        from hydromodal.jsonsafe import json_safe

        args.out.write_text(json.dumps(json_safe(out), indent=2), encoding="utf-8")
        lines.append(f"FRF file: {args.out} (`hydromodal calibrate {args.out}` fits the twin)")
    if args.plot:
        ch.plot(cfg, res, args.plot)
        out["plot"] = args.plot
        lines.append(f"plot: {args.plot}")
    emit(out, args.json, "\n".join(lines))
    return 0


def add_parsers(sub) -> None:
    """Register this group's commands."""
    mass = number(0.0, 1e5)
    fr = sub.add_parser("frf", help="FRFs of the controlled and servo-hydraulic system")
    fr.add_argument("--freqs", default="1,2,5,8,10,15", metavar="LIST|START:STOP:STEP")
    fr.add_argument("--amplitude", type=number(0, 100, lo_open=True), default=5.0,
                    metavar="MM", help="capped by the maximum acceleration per frequency")
    # bounded: every record is kept in memory (1e6 records took 24 GB)
    fr.add_argument("--records", type=integer(1, MAX_RECORDS), default=6, metavar="N",
                    help=f"records averaged per frequency, 1..{MAX_RECORDS}")
    fr.add_argument("--record-s", type=number(0.5, 600), default=10.0, metavar="S")
    fr.add_argument("--from", dest="recordings", nargs="+", metavar="RUN.h5",
                    help="estimate from recorded runs instead (one record per file)")
    fr.add_argument("--frequency", type=number(0, 1000, lo_open=True), metavar="HZ")
    fr.add_argument("--model", choices=("linear", "nonlinear"), default="nonlinear")
    fr.add_argument("--load-mass", type=mass, metavar="KG")
    fr.add_argument("--config", metavar="F")
    fr.add_argument("--json", action="store_true")
    fr.add_argument("--plot", metavar="F.png")
    fr.add_argument("--out", metavar="FRF.json", help="write the FRF with its configuration "
                    "(`hydromodal calibrate FRF.json` fits the twin to it)")
    add_rig_options(fr)
    fr.set_defaults(func=cmd_frf)

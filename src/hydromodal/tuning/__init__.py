"""The tuning method of §2.3.4: the procedure (``procedure.py``), its report and tables
(``report.py``), gain schedules (``schedule.py``) and the sampled linear loop used to
characterise a gain set (``characterise.py``)."""

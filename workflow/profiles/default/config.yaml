# Applied automatically to every run from the repository root (workflow profile).
show-failed-logs: true
rerun-incomplete: true

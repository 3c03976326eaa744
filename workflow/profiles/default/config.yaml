# Local execution on a laptop / workstation.
cores: 2
printshellcmds: true
rerun-incomplete: true
keep-going: false
show-failed-logs: true

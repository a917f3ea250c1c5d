# Local runs (laptop, workstation): `snakemake --profile profiles/default`.
cores: 2
rerun-incomplete: true
keep-going: false
latency-wait: 5

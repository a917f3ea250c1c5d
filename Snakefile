# facedyn: speech-driven facial motion (Saisan, Bissacco, Chiuso, Soatto, ECCV 2004).
# Thin on purpose: the rules live in workflow/rules/, the science in src/facedyn/.
from snakemake.utils import min_version

min_version("9.14.8")


# The demo's config only when no --configfile is given (`make demo`, the lint, a bare dry run).
# A config given on the command line is read alone, each key it leaves out taking the
# schema's default, as `facedyn fit --config` reads it: were config/config.yaml read first,
# its demo settings (tracking.stabilize: none, jobs.sweep_points: 6 ...) would fill those
# keys of the user's config in the workflow and not on the command line.
if not workflow.overwrite_configfiles:

    configfile: "config/config.yaml"


report: "workflow/report/workflow.rst"


include: "workflow/rules/common.smk"
include: "workflow/rules/demo.smk"
include: "workflow/rules/tracking.smk"
include: "workflow/rules/identify.smk"
include: "workflow/rules/synthesize.smk"
include: "workflow/rules/render.smk"
include: "workflow/rules/evaluate.smk"
include: "workflow/rules/sweep.smk"


rule all:
    input:
        all_outputs(),
    default_target: True

# The thesis as its code ran (github.com/tejaey/RL_possibility_theory, src/): the settings of
# protocol_algo/thesis_code_<algo>.yaml and protocol_env/thesis_code_<env>.yaml, each an ordinary
# algo or env option; overrides on the command line still win. README: "The thesis as its code ran".
name: thesis_code

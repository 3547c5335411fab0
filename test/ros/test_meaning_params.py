"""ros.params.core_config: every core setting reaches the OdometryConfig (the first and the last too)."""
from fpc_ros.core import config as cfgmod
from fpc_ros.ros import params as pm


def test_every_core_setting_reaches_the_config_first_and_last_included():
    specs = {s.name: s for s in pm.core_param_specs()}
    values = {n: specs[n].default for n in pm.CORE_NAMES}
    first, last = pm.CORE_NAMES[0], pm.CORE_NAMES[-1]
    assert specs[first].choices, first
    values[first] = next(c for c in specs[first].choices if c != specs[first].default)
    values[last] = specs[last].default + 7
    cfg = pm.core_config(values, "test")
    flat = cfgmod.config_to_params(cfg)
    assert flat[first] == values[first]
    assert {n: flat[n] for n in pm.CORE_NAMES} == values
    assert flat[last] == values[last]

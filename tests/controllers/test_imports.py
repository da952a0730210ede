"""The controllers import without LeRobot; the plugin entry point registers the LeRobot configs."""

import json
import subprocess
import sys


def _run(code: str) -> str:
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return proc.stdout.strip().splitlines()[-1]


def test_controllers_import_without_lerobot():
    code = (
        "import json, sys\n"
        "import lerobot_tact.controllers.whole_body_controller\n"
        "import lerobot_tact.controllers.walking_controller\n"
        "import lerobot_tact.envs.names\n"
        "print(json.dumps(sorted(m for m in sys.modules if m == 'lerobot' or m.startswith('lerobot.'))))\n"
    )
    assert json.loads(_run(code)) == []


def test_plugin_entry_point_registers_the_configs():
    code = (
        "import lerobot_policy_tact\n"
        "from lerobot.configs.policies import PreTrainedConfig\n"
        "from lerobot.envs.configs import EnvConfig\n"
        "import lerobot_tact\n"
        "print(PreTrainedConfig.get_choice_class('tact') is lerobot_tact.TACTConfig,\n"
        "      PreTrainedConfig.get_choice_class('replay') is lerobot_tact.ReplayConfig,\n"
        "      EnvConfig.get_choice_class('kaleido_box') is lerobot_tact.KaleidoBoxEnvConfig)\n"
    )
    assert _run(code) == "True True True"


def test_config_names_are_lazy_and_register_all_three():
    code = (
        "import sys\n"
        "import lerobot_tact\n"
        "before = 'lerobot' in sys.modules\n"
        "from lerobot_tact import TACTConfig\n"
        "from lerobot.configs.policies import PreTrainedConfig\n"
        "from lerobot.envs.configs import EnvConfig\n"
        "print(before, TACTConfig.__name__, PreTrainedConfig.get_choice_class('replay').__name__,\n"
        "      EnvConfig.get_choice_class('kaleido_box').__name__)\n"
    )
    assert _run(code) == "False TACTConfig ReplayConfig KaleidoBoxEnvConfig"

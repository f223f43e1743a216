"""The sweep's command-line flags, as Hydra apps have them, beside lpjax's bare-comma sweeps.

``-h/--help`` (the config groups with their options, every key with its default, range and
meaning, from :mod:`lpjax.config.schema`), ``--hydra-help``, ``--version``, ``-c/--cfg job|hydra|all``
with ``--resolve`` and ``-p/--package`` (the composed config of every grid point, printed; nothing
runs), ``-i/--info [all|config|defaults|defaults-tree|plugins|searchpath]`` (Hydra's own report,
per grid point), ``-m/--multirun``, ``-r/--run`` and ``-sc/--shell-completion
install=bash|uninstall=bash|query=bash`` (completion of ``python -m lpjax.sweep``). A bad flag or
flag value is one line (:class:`~lpjax.config.schema.ConfigError`). Nothing here starts JAX's backend.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys

from lpjax.config.compose import compose_points
from lpjax.config.messages import wrap
from lpjax.config.schema import GROUPS, KEYS, ConfigError, error_line, suggestion  # (importing it registers the schema)
from lpjax.version import __version__

PROG = "python -m lpjax.sweep"

#: name -> (spellings, what it takes: 0 nothing, 1 a value, "?" an optional value), as in Hydra.
OPTIONS = {
    "help": (("-h", "--help"), 0),
    "hydra_help": (("--hydra-help",), 0),
    "version": (("--version",), 0),
    "cfg": (("-c", "--cfg"), 1),
    "resolve": (("--resolve",), 0),
    "package": (("-p", "--package"), 1),
    "info": (("-i", "--info"), "?"),
    "multirun": (("-m", "--multirun"), 0),
    "run": (("-r", "--run"), 0),
    "shell_completion": (("-sc", "--shell-completion"), 0),
}
#: Hydra flags that lpjax.sweep refuses: its config tree is the package's own.
UNSUPPORTED = ("-cp", "--config-path", "-cn", "--config-name", "-cd", "--config-dir", "--experimental-rerun")
CFG_CHOICES = ("job", "hydra", "all")
INFO_CHOICES = ("all", "config", "defaults", "defaults-tree", "plugins", "searchpath")
FLAG_HELP = [
    ("-h, --help", "this help: flags, config groups, every key with its default and range"),
    ("--hydra-help", "Hydra's flags and how lpjax.sweep treats them"),
    ("--version", "lpjax's and Hydra's versions"),
    ("-c, --cfg job|hydra|all", "print the composed config of every grid point and exit, running nothing "
                                "(--resolve: interpolations resolved; -p, --package KEY: only that node)"),
    ("-i, --info [WHAT]", f"Hydra's information per grid point: {'|'.join(INFO_CHOICES)} (default all)"),
    ("-m, --multirun", "Hydra's multirun: one job per value through hydra/launcher= (shards, clusters)"),
    ("-sc, --shell-completion", "install=bash | uninstall=bash: eval \"$(python -m lpjax.sweep -sc install=bash)\" "
                                "completes keys, groups and options after python -m lpjax.sweep"),
]


@dataclasses.dataclass
class Args:
    overrides: list = dataclasses.field(default_factory=list)
    help: bool = False
    hydra_help: bool = False
    version: bool = False
    cfg: str | None = None
    resolve: bool = False
    package: str | None = None
    info: str | None = None
    multirun: bool = False
    run: bool = False
    shell_completion: bool = False


def _spellings() -> dict[str, str]:
    return {spelling: name for name, (spellings, _) in OPTIONS.items() for spelling in spellings}


def parse(argv: list[str]) -> Args:
    """Split ``argv`` into Hydra's flags and the overrides (anything not starting with ``-``)."""

    spellings = _spellings()
    args = Args()
    tokens = list(argv)
    i = 0
    while i < len(tokens):
        token = tokens[i]
        i += 1
        if not token.startswith("-") or token == "-":
            args.overrides.append(token)
            continue
        flag, has_value, inline = token.partition("=")
        if flag in UNSUPPORTED:
            raise ConfigError(f"{flag}: not supported by lpjax.sweep (its config tree is the package's conf/); "
                              "set keys on the command line (scenario.starts=..., see --help)")
        name = spellings.get(flag)
        if name is None:
            known = sorted(spellings, key=lambda s: (s.lstrip("-"), s))
            raise ConfigError(f"{flag}: unknown option; lpjax.sweep takes {', '.join(known)}"
                              + suggestion(flag, list(spellings)))
        takes = OPTIONS[name][1]
        if takes == 0:
            if has_value:
                raise ConfigError(f"{token}: {flag} takes no value")
            setattr(args, name, True)
            continue
        if has_value:
            value = inline
        elif takes == 1:
            if i >= len(tokens):
                allowed = f"one of [{', '.join(CFG_CHOICES)}]" if name == "cfg" else "a value"
                raise ConfigError(f"{flag}: needs a value, {allowed}")
            value = tokens[i]
            i += 1
        elif i < len(tokens) and tokens[i] in INFO_CHOICES:  # an optional value: only a known one is taken
            value = tokens[i]
            i += 1
        else:  # (an override after the flag stays an override)
            value = "all"
        setattr(args, name, value)
    if args.cfg is not None and args.cfg not in CFG_CHOICES:
        raise ConfigError(error_line("--cfg", args.cfg, f"one of [{', '.join(CFG_CHOICES)}]")
                          + suggestion(args.cfg, CFG_CHOICES))
    if args.info is not None and args.info not in INFO_CHOICES:
        raise ConfigError(error_line("--info", args.info, f"one of [{', '.join(INFO_CHOICES)}]")
                          + suggestion(args.info, INFO_CHOICES))
    return args


# --- --help -------------------------------------------------------------------------------------

GROUP_NOTES = {
    "scenario": "The game: starts, goals, obstacles, constrained region (scenario.* keys).",
    "controller": "The control method and its switches (controller.* keys).",
    "fidelity": "The flags where the paper and its released code differ (fidelity.* keys).",
    "sensor": "How robots see: the exact sampled spheres, a lidar or a depth camera, imperfections (sensor.* keys).",
    "hydra/launcher": "With -m, where the jobs run: lpjax_local (local processes), lpjax_slurm.",
}


def _default_text(value) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isinf(value):
            return ".inf" if value > 0 else "-.inf"
        return repr(value) if len(repr(value)) <= 10 else f"{value:.6g}"
    if isinstance(value, (list, dict)):
        text = str(value).replace("inf", ".inf").replace("'", "")
        return text if len(text) <= 48 else text[:45] + "..."
    return str(value)


def _compose_default():
    """(unresolved cfg, resolved cfg, {group: options}) of the default config (no override)."""
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra
    from omegaconf import OmegaConf

    with initialize_config_module("lpjax.conf", version_base=None):
        loader = GlobalHydra.instance().config_loader()
        options = {group: loader.get_group_options(group) for group in (*GROUPS, "hydra/launcher")}
        composed = compose("config", overrides=[])
    raw = OmegaConf.masked_copy(composed, [k for k in composed.keys() if k != "hydra"])
    resolved = OmegaConf.to_container(raw, resolve=True)
    return OmegaConf.to_container(raw, resolve=False), resolved, options


def _select(tree, dotted: str):
    for part in dotted.split("."):
        tree = tree[part]
    return tree


def help_text(doc: str) -> str:
    """``--help``: usage, what the command does, the flags, the config groups and every key."""

    raw, resolved, options = _compose_default()
    chosen = {group: resolved[group]["name"] for group in GROUPS}
    lines = [f"usage: {PROG} [KEY=VALUE | KEY=A,B,C | 'KEY=range(...)' ...] [FLAGS]", ""]
    lines += wrap("Monte-Carlo batches of the quadrotor simulator. Every grid point (each combination of "
                  "the swept values) runs run 0, the nominal run from the scenario's starts, and mc.runs runs "
                  "from jittered starts: mc.runs=N gives N + 1 runs. Results go to hydra.run.dir: "
                  "runs.parquet, summary.csv, config.yaml, meta.json (docs/sweeps.md).")
    examples = [("", "doorway, LivePoint, 256 runs"),
                ("liveness.thresh=0.1,0.3,0.5 mc.runs=99", "three grid points, one compile"),
                ("scenario=intersection record=[0,1]", "plot runs 0 and 1"),
                ("--cfg job cbf.delta=0.12", "the composed config; nothing runs")]
    lines += ["", "Examples:"] + [f"  {(PROG + ' ' + args).ljust(62)}# {what}" for args, what in examples]
    lines += ["", "Flags (Hydra's):"]
    for flag, text in FLAG_HELP:
        lines += wrap(text, f"  {flag.ljust(26)}", " " * 28)
    lines += ["", "Config groups (GROUP=OPTION; * the default):"]
    for group, names in options.items():
        default = chosen.get(group, "basic" if group == "hydra/launcher" else None)
        shown = ", ".join(n + ("*" if n == default else "") for n in names)
        lines += wrap(f"{shown}. {GROUP_NOTES.get(group, '')}", f"  {group.ljust(16)}", " " * 18)
    lines += [""] + wrap(f"Keys (KEY = default: allowed values; meaning). Defaults as composed, scenario.* "
                         f"those of scenario={chosen['scenario']}. Grid points that differ only in 'dynamic' "
                         "keys share one compiled program; any other key compiles once per value:")
    section = None
    for name, spec in KEYS.items():
        top = name.split(".")[0]
        if top != section:
            section = top
            lines.append("")
        try:
            value = _select(resolved, name)
            written = _select(raw, name)
        except (KeyError, TypeError):
            continue
        default = _default_text(value)
        if isinstance(written, str) and "${" in written and written != value:
            default += f" (= {written})"
        notes = [spec.allowed()]
        if spec.meta.get("doc"):
            notes.append(spec.meta["doc"].replace(" (static)", "").replace("; static)", ")"))
        if spec.meta.get("dynamic"):
            notes.append("dynamic")
        lines += wrap(f"{name} = {default}: {'; '.join(notes)}", "  ", "      ")
    lines += ["", "Every key, its type, range and default: lpjax/schema.py. Outputs and their columns: "
                  "docs/sweeps.md."]
    return "\n".join(lines)


def hydra_help() -> str:
    """``--hydra-help``: Hydra's flags, and what lpjax.sweep does with each."""
    import hydra


    lines = wrap(f"Hydra {hydra.__version__}: lpjax.sweep composes lpjax's config tree (pkg://lpjax.conf) "
                 "with Hydra and expands sweeps itself (KEY=A,B runs one batch per static group, no -m).") + [""]
    for flag, text in FLAG_HELP:
        lines += wrap(text, f"  {flag.ljust(26)}", " " * 28)
    lines += wrap(f"{', '.join(UNSUPPORTED)}: refused (the config tree is the package's).", "  ", "    ")
    lines += wrap("Override grammar (Hydra's): key=value, +key=value (add), ~key (delete), group=option, "
                  "key=a,b,c, 'key=range(start,stop,step)', 'key=choice(a,b)', hydra.run.dir=DIR.", "  ", "    ")
    return "\n".join(lines)


def version_text() -> str:
    import hydra

    return f"lpjax {__version__} (Hydra {hydra.__version__})"


# --- --cfg --------------------------------------------------------------------------------------

def show_cfg(points, kind: str, resolve: bool = False, package: str | None = None) -> str:
    """The composed config of every grid point as YAML (``kind``: job, hydra or all), as Hydra's
    ``--cfg`` prints it; several grid points are YAML documents, each headed by its swept values."""
    from omegaconf import OmegaConf

    composed = compose_points(points, resolve=False)
    documents = []
    for index, (point, (cfg, hydra_cfg)) in enumerate(zip(points, composed)):
        hydra_node = OmegaConf.to_container(hydra_cfg, resolve=False)
        for name in ("help", "hydra_help"):
            hydra_node.pop(name, None)
        tree = {}
        if kind in ("hydra", "all"):
            tree["hydra"] = hydra_node
        if kind in ("job", "all"):
            tree.update(OmegaConf.to_container(cfg, resolve=False))
        node = OmegaConf.create(tree)
        if kind in ("hydra", "all") and resolve:
            from hydra.core.hydra_config import HydraConfig

            HydraConfig.instance().set_config(OmegaConf.create({"hydra": hydra_cfg}))
        if resolve:
            OmegaConf.resolve(node)
        text = ""
        if package not in (None, "", "_global_"):
            selected = OmegaConf.select(node, package)
            if selected is None:
                raise ConfigError(f"--package={package}: not a node of the composed config")
            text = f"# @package {package}\n" + (OmegaConf.to_yaml(selected) if OmegaConf.is_config(selected)
                                                 else f"{selected}\n")
        else:
            text = OmegaConf.to_yaml(node)
        if len(points) > 1:
            values = ", ".join(f"{k}={v}" for k, v in point.values.items())
            text = f"---\n# grid point {index}: {values}\n" + text
        documents.append(text)
    return "".join(documents).rstrip("\n")


# --- --info -------------------------------------------------------------------------------------

def show_info(points, info: str) -> int:
    """Hydra's own ``--info`` report of every grid point (validated first: a bad value is one line)."""
    import hydra

    compose_points(points)

    @hydra.main(config_path="pkg://lpjax.conf", config_name="config", version_base=None)
    def app(cfg) -> None:  # never called: Hydra prints the information instead of running
        raise AssertionError("--info ran the job")

    import logging

    saved = sys.argv
    root = logging.getLogger()
    for index, point in enumerate(points):
        if len(points) > 1:
            print(f"# grid point {index}: " + ", ".join(f"{k}={v}" for k, v in point.values.items()), flush=True)
        handlers, level = list(root.handlers), root.level
        sys.argv = [saved[0] if saved else PROG, "--info", info, *point.overrides]
        try:
            app()
        finally:  # Hydra's --info adds a stdout handler to the root logger each time: one report each
            sys.stdout.flush()
            sys.argv = saved
            root.handlers[:] = handlers
            root.setLevel(level)
    return 0


# --- --shell-completion -------------------------------------------------------------------------

BASH_SCRIPT = r"""# bash completion of `python -m lpjax.sweep` (other python commands keep their own completion)
export _LPJAX_SWEEP_OLD_COMP="$(complete -p python 2>/dev/null)"
_lpjax_sweep_previous=$(complete -p python 2>/dev/null | sed -n 's/.*-F \([^ ]*\).*/\1/p')
_lpjax_sweep_complete()
{
    local words=($COMP_LINE)
    if [ "${words[1]}" == "-m" ] && [ "${words[2]}" == "lpjax.sweep" ]; then
        local word=""
        if [ "${COMP_LINE: -1}" != " " ]; then word=${words[${#words[@]}-1]}; fi
        local choices
        choices=$(COMP_LINE="$COMP_LINE" "${words[0]}" -m lpjax.sweep -sc query=bash 2>/dev/null)
        COMPREPLY=($(compgen -W "$choices" -- "$word"))
    elif [ -n "$_lpjax_sweep_previous" ]; then
        "$_lpjax_sweep_previous" "$@"
    fi
}
COMP_WORDBREAKS=${COMP_WORDBREAKS//=}
complete -o nospace -o default -F _lpjax_sweep_complete python python3
"""

BASH_UNINSTALL = r"""complete -r python python3 2>/dev/null
unset -f _lpjax_sweep_complete
unset _lpjax_sweep_previous
eval "$_LPJAX_SWEEP_OLD_COMP"
unset _LPJAX_SWEEP_OLD_COMP
"""


def completions(line: str) -> list[str]:
    """Candidates for the last word of ``line`` (a command line that starts ``python -m lpjax.sweep``):
    flags, config groups and their options, keys (Hydra's own completion over lpjax's config)."""
    from hydra import initialize_config_module
    from hydra.core.global_hydra import GlobalHydra
    from hydra._internal.core_plugins.bash_completion import BashCompletion

    head, found, rest = line.partition("lpjax.sweep")
    rest = rest if found else line
    new_word = rest == "" or rest.endswith(" ")
    words = rest.split()
    word = "" if new_word or not words else words.pop()
    if word.startswith("-"):
        return sorted(s for s in _spellings() if s.startswith(word))
    kept = [w for w in words if not w.startswith("-") and "=" in w and not w.startswith(("install=", "query="))]
    with initialize_config_module("lpjax.conf", version_base=None):
        plugin = BashCompletion(GlobalHydra.instance().config_loader())
        # -m: sweep values (a,b) in the words before are allowed when Hydra composes them
        return plugin._query(config_name="config", line=" ".join(["-m", *kept, word]))


def shell_completion(overrides: list[str]) -> int:
    """``-sc install=bash`` / ``uninstall=bash`` print a script to eval; ``query=bash`` the completions
    of ``$COMP_LINE``."""

    commands = [o for o in overrides if o.partition("=")[0] in ("install", "uninstall", "query")]
    if len(commands) != 1:
        raise ConfigError("--shell-completion: needs one of install=bash, uninstall=bash, query=bash "
                          f"(got {' '.join(overrides) or 'none'})")
    command, _, shell = commands[0].partition("=")
    if shell != "bash":
        raise ConfigError(error_line(command, shell, "bash (zsh: autoload bashcompinit && bashcompinit first)"))
    if command == "install":
        print(BASH_SCRIPT, end="")
    elif command == "uninstall":
        print(BASH_UNINSTALL, end="")
    else:
        print(" ".join(completions(os.environ.get("COMP_LINE", ""))))
    return 0

"""The Fetch agents a scenario or `--agent` can name, built from an `agent` string
(scenarios/fetch/schema.parse_agent_spec):

    expert                      the scripted expert (ground truth; built by the pipeline)
    replay                      the scenario's `replies`, in order
    embedded[:WEIGHTS]          the network trained here (vlm/fetch/embedded_agent.py)
    hf:DIR[,options]            a local transformers checkpoint (vlm/fetch/hf_agent.py)
    openai:URL[,options]        an OpenAI-compatible chat server (vlm/fetch/openai_agent.py;
                                its retry limits: common/http_retry.RetryPolicy)

Every policy but the expert gets only the Observation (skills/fetch/policies.py) and
answers in OWMM-Agent's JSON; its `name` goes into summary.json's `agent`.
"""
from __future__ import annotations

from common.errors import UserError
from scenarios.fetch.schema import AgentSpec, parse_agent_spec


def _number(spec: AgentSpec, key: str, default, kind=float, lo=None, hi=None):
    text = spec.option(key)
    if text is None:
        return default
    try:
        value = kind(text)
    except ValueError:
        raise UserError(f"--agent {spec.kind}: option {key}={text!r} is not a {kind.__name__}") from None
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise UserError(f"--agent {spec.kind}: option {key}={value} is outside {lo}..{hi}")
    return value


def _flag(spec: AgentSpec, key: str) -> bool:
    text = (spec.option(key) or "0").lower()
    if text not in ("0", "1", "true", "false", "yes", "no"):
        raise UserError(f"--agent {spec.kind}: option {key}={text!r} is not 0/1/true/false")
    return text in ("1", "true", "yes")


def make_policy(agent: str | AgentSpec, *, replies=()):
    """The policy object for `agent` ("expert" is returned as the string "expert": the
    pipeline builds the ExpertPolicy from the station's ground truth)."""
    spec = agent if isinstance(agent, AgentSpec) else parse_agent_spec(agent)
    if spec.kind == "expert":
        return "expert"
    if spec.kind == "replay":
        from vlm.fetch.observation import ReplayPolicy

        return ReplayPolicy(replies)
    if spec.kind == "embedded":
        from vlm.fetch.embedded_agent import EmbeddedAgent

        # One torch thread by default: the simulation and other eval workers share the cores,
        # and two threads on a loaded 2-core machine made a decision ~5x slower (590 vs 111 ms
        # median in owmm_steps with the dataset generator running).
        return EmbeddedAgent.load(spec.target or None, threads=_number(spec, "threads", 1, int, 1, 64))
    image_size = _number(spec, "image_size", 512, int, 16, 4096)
    if spec.kind == "hf":
        from vlm.fetch.hf_agent import HfAgent

        return HfAgent(model_dir=spec.target, template=spec.option("template"),
                       trust_remote_code=_flag(spec, "trust_remote_code"),
                       max_new_tokens=_number(spec, "max_new_tokens", 512, int, 1, 32768),
                       threads=_number(spec, "threads", 2, int, 1, 64), image_size=image_size)
    from common.http_retry import RetryPolicy
    from vlm.fetch.openai_agent import OpenAiAgent

    d = RetryPolicy()
    retry = RetryPolicy(attempts=_number(spec, "attempts", d.attempts, int, 1, 100),
                        backoff=_number(spec, "backoff", d.backoff, float, 0.0, 3600.0),
                        max_backoff=_number(spec, "max_backoff", d.max_backoff, float, 0.0, 3600.0),
                        deadline=_number(spec, "deadline", d.deadline, float, 0.1, 86400.0),
                        jitter_seed=_number(spec, "jitter_seed", None, int, 0, 2**32 - 1))
    return OpenAiAgent(url=spec.target, model=spec.option("model"), template=spec.option("template"),
                       timeout=_number(spec, "timeout", 120.0, float, 0.1, 3600.0),
                       max_tokens=_number(spec, "max_tokens", 1024, int, 1, 32768),
                       api_key_env=spec.option("api_key_env", "OPENAI_API_KEY"), image_size=image_size,
                       retry=retry.check("--agent openai"))


def agent_name(policy) -> str:
    return "expert" if policy == "expert" else str(getattr(policy, "name", type(policy).__name__))

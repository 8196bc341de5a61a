"""The knowledge layer: everything that talks to the Prolog planner and D-FOCI reasoner.

- ``engine``: the one embedded SWI-Prolog engine (the only module that imports pyswip);
- ``domain``: load a domain file and ask it for plans, closures, terminations, layouts;
- ``values``: the small frozen values the answers come as (Option, Closure, ...);
- ``layout``: the observation layout, which decodes and encodes vectors with no Prolog call;
- ``errors``: the errors a request raises, each naming what is at fault.

    >>> taxi = load_domain("taxi")
    >>> taxi.plan(["at(p1,r)", "dest(p1,g)"], "deliver_all")
    (Option(name='pick', args=('p1',)), Option(name='drop', args=('p1',)))
"""

from hdreprel.knowledge.engine import DEFAULT_QUERY_LIMIT, set_query_time_limit
from hdreprel.knowledge.errors import (
    DeepTermError,
    DomainLoadError,
    DomainReplacedError,
    DomainWarning,
    MalformedFactError,
    NoPlanError,
    PlanTimeoutError,
    PrologError,
    QueryTimeoutError,
    UnknownOptionError,
    UnknownTaskError,
)
from hdreprel.knowledge.handle import Domain, load_domain
from hdreprel.knowledge.layout import Field, ObservationLayout
from hdreprel.knowledge.values import (
    Alternative,
    Change,
    Closure,
    Effects,
    Hindsight,
    Literal,
    Option,
    OptionStatus,
    PlanResult,
    Problem,
    Statement,
    StepExplanation,
)

__all__ = [
    "DEFAULT_QUERY_LIMIT",
    "Alternative",
    "Change",
    "Closure",
    "DeepTermError",
    "Domain",
    "DomainLoadError",
    "DomainReplacedError",
    "DomainWarning",
    "Effects",
    "Field",
    "Hindsight",
    "Literal",
    "MalformedFactError",
    "NoPlanError",
    "ObservationLayout",
    "Option",
    "OptionStatus",
    "PlanResult",
    "PlanTimeoutError",
    "Problem",
    "PrologError",
    "QueryTimeoutError",
    "Statement",
    "StepExplanation",
    "UnknownOptionError",
    "UnknownTaskError",
    "load_domain",
    "set_query_time_limit",
]

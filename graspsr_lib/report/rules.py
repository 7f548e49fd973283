"""Rules stated once: the long decision rules the results record, each named and printed in the report's
``## Rules`` section, and referred to by name wherever a claim cell, a verdict or a protocol repeats it.

A rule is a protocol item whose key names a rule (``noise rule``, ``convergence_rule``, ``rule``) and whose
text is at least :data:`MIN_RULE_CHARS` long (shorter ones read better in place). Its name is the key in
words (``convergence rule``); a bare ``rule`` is named after its output (``claims_table_2_1 rule``); two
different texts under one name are numbered. :func:`refer` replaces every occurrence of a rule's text by a
link to its entry, longest rule first, so a verdict that embeds a rule (the SR verdicts embed the
convergence rule) keeps its own evidence and loses only the repetition.
"""
from __future__ import annotations

from dataclasses import dataclass

from graspsr_lib.report.protocols import flatten
from graspsr_lib.report.results import NotebookResults

RULES_ANCHOR = "rules"
#: Rule texts shorter than this stay where they are.
MIN_RULE_CHARS = 80


@dataclass(frozen=True)
class Rule:
    """One named rule: ``name`` (the link text) and its whole ``text``."""

    name: str
    text: str

    @property
    def link(self) -> str:
        """Markdown link to the rule's entry in the ``## Rules`` section."""
        return f"[{self.name}](#{RULES_ANCHOR})"


def is_rule_key(key: str) -> bool:
    """Whether a (dotted) protocol or verdict key names a rule (its last part holds the word ``rule``)."""
    return "rule" in key.rsplit(".", 1)[-1].lower()


def _name(key: str, output: str) -> str:
    words = key.rsplit(".", 1)[-1].replace("_", " ").strip()
    return f"{output} rule" if words.lower() == "rule" else words


def collect_rules(results: dict[str, NotebookResults]) -> list[Rule]:
    """Every distinct rule text in the protocols of ``results``' outputs, in notebook and output order."""
    rules: list[Rule] = []
    seen: dict[str, Rule] = {}
    for notebook in results.values():
        for entry in notebook.manifest.get("outputs", []):
            for key, value in flatten(entry.get("protocol") or {}).items():
                if not (is_rule_key(key) and isinstance(value, str) and len(value) >= MIN_RULE_CHARS):
                    continue
                text = value.strip()
                if text in seen:
                    continue
                name = _name(key, str(entry.get("name", notebook.notebook)))
                taken = sum(1 for r in rules if r.name == name or r.name.startswith(f"{name} ("))
                rule = Rule(name if not taken else f"{name} ({taken + 1})", text)
                rules.append(rule)
                seen[text] = rule
    return rules


def refer(text: str, rules: list[Rule]) -> str:
    """``text`` with every occurrence of a rule's text replaced by :attr:`Rule.link` (longest rule first)."""
    for rule in sorted(rules, key=lambda r: len(r.text), reverse=True):
        text = text.replace(rule.text, rule.link)
    return text


def rules_section(rules: list[Rule]) -> list[str]:
    """``## Rules``: each rule once, named as the report's links name it."""
    if not rules:
        return []
    lines = [f'<a id="{RULES_ANCHOR}"></a>', "", "## Rules", "",
             "The decision rules the verdicts and tables use, each stated once; the report links them by name.", ""]
    return lines + [f"- **{rule.name}**: {rule.text}" for rule in rules] + [""]

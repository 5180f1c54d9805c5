"""Sphinx directive rendering an argparse parser as a command-line reference.

Usage in a page::

    .. argparse-reference:: omm_colloid.cli:build_parser

One section per subcommand: its description, its usage line and one entry per option with
its help text and default. The parser is built when the docs are built, so the reference is
always the installed CLI's. The nodes are made directly (no reStructuredText is parsed from
help texts), so help strings cannot break the build.
"""
import argparse
import importlib

from docutils import nodes
from docutils.parsers.rst import Directive


def _parser(spec):
    module, func = spec.split(":")
    return getattr(importlib.import_module(module), func)()


def _help_text(parser, action):
    if not action.help or action.help == argparse.SUPPRESS:
        return ""
    fmt = parser._get_formatter()
    text = fmt._expand_help(action)
    if (action.default not in (None, False, argparse.SUPPRESS) and "%(default)" not in
            (action.help or "") and "default" not in text and action.option_strings
            and action.nargs != 0):
        text += f" (default: {action.default})"
    return text


def _options(parser):
    items = nodes.definition_list()
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        fmt = parser._get_formatter()
        if action.option_strings:
            term_text = fmt._format_action_invocation(action)
        else:
            term_text = fmt._metavar_formatter(action, action.dest)(1)[0]
        item = nodes.definition_list_item()
        item += nodes.term("", "", nodes.literal(term_text, term_text))
        body = nodes.definition()
        body += nodes.paragraph(text=_help_text(parser, action) or "-")
        item += body
        items += item
    return items


def _section(doc, title, ident, parser):
    sec = nodes.section(ids=[ident], names=[nodes.fully_normalize_name(title)])
    sec += nodes.title(text=title)
    if parser.description:
        for para in parser.description.split("\n\n"):
            sec += nodes.paragraph(text=" ".join(para.split()))
    usage = parser.format_usage().strip()
    sec += nodes.literal_block(usage, usage)
    sec += _options(parser)
    doc.note_implicit_target(sec, sec)
    return sec


class ArgparseReference(Directive):
    required_arguments = 1
    has_content = False

    def run(self):
        doc = self.state.document
        parser = _parser(self.arguments[0])
        out = []
        top = parser.format_help().strip()
        out.append(nodes.literal_block(top, top))
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                helps = {a.dest: a.help for a in action._choices_actions}
                for name, sub in action.choices.items():
                    sec = _section(doc, f"{parser.prog} {name}", f"cli-{name}", sub)
                    if helps.get(name) and not sub.description:
                        sec.insert(1, nodes.paragraph(text=helps[name]))
                    out.append(sec)
        return out


def setup(app):
    app.add_directive("argparse-reference", ArgparseReference)
    return {"version": "1.0", "parallel_read_safe": True}

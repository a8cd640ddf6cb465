//! Command-line values shared by the subcommands, drawn from `dynamics::Domain`'s registry so
//! that a new domain needs no edit here.

use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
use dynamics::Domain;

/// The domains as clap's possible values, each with its description for `--help`.
fn domain_values() -> Vec<PossibleValue> {
    Domain::ALL.iter().map(|d| PossibleValue::new(d.name()).help(d.description())).collect()
}

/// clap's parser of a domain's short name (`sm`, `cp`, …).
pub fn domain() -> impl TypedValueParser<Value = Domain> {
    PossibleValuesParser::new(domain_values())
        .map(|name| name.parse::<Domain>().expect("one of the possible values"))
}

/// One domain, or every domain in [`Domain::ALL`]'s order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// This domain.
    One(Domain),
    /// All of them.
    All,
}

impl Target {
    /// The domains to run, in order.
    pub fn domains(self) -> Vec<Domain> {
        match self {
            Self::One(domain) => vec![domain],
            Self::All => Domain::ALL.to_vec(),
        }
    }
}

/// clap's parser of a domain's short name or `all`.
pub fn target() -> impl TypedValueParser<Value = Target> {
    let mut values = domain_values();
    values.push(PossibleValue::new("all").help("every domain, one after the other"));
    PossibleValuesParser::new(values).map(|name| match name.as_str() {
        "all" => Target::All,
        name => Target::One(name.parse::<Domain>().expect("one of the possible values")),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Args {
        #[arg(value_parser = target())]
        target: Target,
    }

    #[test]
    fn every_domain_and_all_parse_and_nothing_else_does() {
        for domain in Domain::ALL {
            assert_eq!(Args::try_parse_from(["x", domain.name()]).unwrap().target, Target::One(domain));
        }
        assert_eq!(Args::try_parse_from(["x", "all"]).unwrap().target, Target::All);
        assert_eq!(Target::All.domains(), Domain::ALL.to_vec());
        let message = Args::try_parse_from(["x", "cartpole"]).unwrap_err().to_string();
        assert!(message.contains("invalid value 'cartpole'"), "{message}");
        assert!(message.contains("[possible values: sm, cp, 3cp, quad, linear, all]"), "{message}");
    }
}

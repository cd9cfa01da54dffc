//! MAVLink endpoint URLs in the usual form: `udpin:HOST:PORT` (bind and answer whoever
//! talks) and `udpout:HOST:PORT` (send to that address from an ephemeral port).

use std::fmt;
use std::net::{SocketAddr, ToSocketAddrs};
use std::str::FromStr;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Endpoint {
    /// Bind this address; reply to the address each vehicle speaks from.
    UdpIn(SocketAddr),
    /// Send to this address from an ephemeral local port.
    UdpOut(SocketAddr),
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EndpointError {
    #[error("`{0}`: expected udpin:HOST:PORT or udpout:HOST:PORT")]
    Syntax(String),
    #[error("`{0}`: cannot resolve the address")]
    Address(String),
}

impl FromStr for Endpoint {
    type Err = EndpointError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (kind, rest) = s
            .split_once(':')
            .ok_or_else(|| EndpointError::Syntax(s.to_owned()))?;
        if !rest.contains(':') {
            return Err(EndpointError::Syntax(s.to_owned()));
        }
        let addr = rest
            .to_socket_addrs()
            .ok()
            .and_then(|mut a| a.next())
            .ok_or_else(|| EndpointError::Address(s.to_owned()))?;
        match kind {
            "udpin" | "udp" => Ok(Endpoint::UdpIn(addr)),
            "udpout" => Ok(Endpoint::UdpOut(addr)),
            _ => Err(EndpointError::Syntax(s.to_owned())),
        }
    }
}

impl fmt::Display for Endpoint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Endpoint::UdpIn(a) => write!(f, "udpin:{a}"),
            Endpoint::UdpOut(a) => write!(f, "udpout:{a}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_usual_forms() {
        assert_eq!(
            "udpin:0.0.0.0:14540".parse::<Endpoint>(),
            Ok(Endpoint::UdpIn("0.0.0.0:14540".parse().unwrap()))
        );
        assert_eq!(
            "udpout:127.0.0.1:14550".parse::<Endpoint>(),
            Ok(Endpoint::UdpOut("127.0.0.1:14550".parse().unwrap()))
        );
        assert!(matches!(
            "tcp:1.2.3.4:5".parse::<Endpoint>(),
            Err(EndpointError::Syntax(_))
        ));
        assert!(matches!(
            "udpin:14540".parse::<Endpoint>(),
            Err(EndpointError::Syntax(_))
        ));
        assert!(matches!(
            "udpin:1.2.3.4:notaport".parse::<Endpoint>(),
            Err(EndpointError::Address(_))
        ));
    }
}

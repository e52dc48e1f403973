//! A loopback TCP port reserved for as long as a test needs it.
//!
//! Tests start Zenoh listeners (the daemon, a router, the netem relay) on an explicit port, because neither
//! the daemon's runtime nor a spawned binary reports the port it bound. Picking one by binding `127.0.0.1:0`
//! and closing the socket at once leaves a window in which anything on the machine can take the port —
//! another test's `bind(…:0)`, an outgoing connection's source port — and the listener then fails to start.
//!
//! [`Port::reserve`] keeps its socket instead: bound with `SO_REUSEADDR` and never listening, it keeps the
//! kernel from handing the port out (neither `bind(…:0)` nor `connect` picks a port that has a bound socket),
//! while a listener that sets `SO_REUSEADDR` itself — Zenoh's TCP and TLS links do, and so does the standard
//! library's `TcpListener::bind` — still binds and listens on it: Linux lets `SO_REUSEADDR` sockets share a
//! port as long as no other one of them listens. Connections go to the listener (the reservation never
//! accepts), and the port stays reserved while the listener restarts (a router going down and coming back)
//! until the [`Port`] is dropped. What can still collide: a second listener, or a process that binds this very
//! number on purpose. (These are Linux semantics; the BSDs need `SO_REUSEPORT` for the same sharing.)

use std::net::{Ipv4Addr, SocketAddr};

use socket2::{Domain, Socket, Type};

/// A loopback TCP port the kernel hands to nobody else while this value lives (see the module docs).
#[derive(Debug)]
pub struct Port {
    /// Held for its binding only: never listens, never connects.
    _reservation: Socket,
    number: u16,
}

impl Port {
    /// Reserves a free loopback port chosen by the kernel.
    ///
    /// # Panics
    /// When no socket can be created or bound (the test could not run anyway).
    #[must_use]
    pub fn reserve() -> Self {
        let socket = Socket::new(Domain::IPV4, Type::STREAM, None)
            .expect("a TCP socket for a port reservation");
        socket
            .set_reuse_address(true)
            .expect("SO_REUSEADDR on the port reservation");
        socket
            .bind(&SocketAddr::from((Ipv4Addr::LOCALHOST, 0)).into())
            .expect("binding 127.0.0.1:0 for a port reservation");
        let number = socket
            .local_addr()
            .ok()
            .and_then(|a| a.as_socket())
            .map(|a| a.port())
            .expect("the reserved port");
        Self {
            _reservation: socket,
            number,
        }
    }

    /// The port number.
    #[must_use]
    pub fn number(&self) -> u16 {
        self.number
    }

    /// The Zenoh endpoint on it, `tcp/127.0.0.1:<port>`.
    #[must_use]
    pub fn tcp(&self) -> String {
        format!("tcp/127.0.0.1:{}", self.number)
    }
}

/// The port number, so that `format!("tcp/127.0.0.1:{port}")` reads as it would with a `u16`.
impl std::fmt::Display for Port {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.number.fmt(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Read, Write};
    use std::net::{TcpListener, TcpStream};

    #[test]
    fn a_reuseaddr_listener_takes_the_reserved_port_and_gets_its_connections() {
        let port = Port::reserve();
        for _ in 0..2 {
            // Twice: the port stays reserved while the listener is down and is free for it again.
            let listener = TcpListener::bind(("127.0.0.1", port.number())).unwrap();
            let mut client = TcpStream::connect(("127.0.0.1", port.number())).unwrap();
            client.write_all(b"hi").unwrap();
            let (mut accepted, _) = listener.accept().unwrap();
            let mut got = [0; 2];
            accepted.read_exact(&mut got).unwrap();
            assert_eq!(&got, b"hi");
            // A second listener is refused while the first listens.
            assert!(TcpListener::bind(("127.0.0.1", port.number())).is_err());
        }
        assert_eq!(port.tcp(), format!("tcp/127.0.0.1:{}", port.number()));
        assert_eq!(port.to_string(), port.number().to_string());
    }

    #[test]
    fn the_kernel_hands_a_reserved_port_to_nobody_else() {
        let port = Port::reserve();
        // A socket without SO_REUSEADDR cannot bind it.
        let plain = Socket::new(Domain::IPV4, Type::STREAM, None).unwrap();
        let addr = SocketAddr::from((Ipv4Addr::LOCALHOST, port.number()));
        assert!(plain.bind(&addr.into()).is_err());
        // Neither other reservations nor ephemeral binds get it.
        let others: Vec<Port> = (0..64).map(|_| Port::reserve()).collect();
        assert!(others.iter().all(|p| p.number() != port.number()));
        for _ in 0..2000 {
            let l = TcpListener::bind("127.0.0.1:0").unwrap();
            assert_ne!(l.local_addr().unwrap().port(), port.number());
        }
        // Nor outgoing connections, as their source port.
        let server = TcpListener::bind("127.0.0.1:0").unwrap();
        for _ in 0..200 {
            let c = TcpStream::connect(server.local_addr().unwrap()).unwrap();
            assert_ne!(c.local_addr().unwrap().port(), port.number());
            drop(server.accept().unwrap());
        }
    }
}

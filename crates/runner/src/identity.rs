//! Stable hashes of serialisable values: canonical JSON + FNV-1a (job ids and sample keys,
//! see [`crate::spec::JobSpec`]).
//!
//! Canonical form: object keys sorted byte-wise (explicitly, so a workspace crate enabling
//! serde_json's `preserve_order` cannot change ids), floats printed as Rust's shortest
//! round-trip exponent form (`0.1`, `0.10`, `1e-1` all parse to the same f64 and print `1e-1`),
//! −0 printed as 0, integers as integers. Hash: 64-bit FNV-1a, which is fully specified, so ids
//! are identical across builds, platforms and Rust versions (std's hasher is not).

use serde_json::Value;

/// Append the canonical text of `v` to `out`.
pub fn canonical(v: &Value, out: &mut String) {
    match v {
        Value::Null => out.push_str("null"),
        Value::Bool(b) => out.push_str(if *b { "true" } else { "false" }),
        Value::Number(n) => {
            if let Some(i) = n.as_i64() {
                out.push_str(&i.to_string());
            } else if let Some(u) = n.as_u64() {
                out.push_str(&u.to_string());
            } else {
                let f = n.as_f64().unwrap_or(f64::NAN);
                let f = if f == 0.0 { 0.0 } else { f };
                out.push_str(&format!("{f:e}"));
            }
        }
        Value::String(s) => out.push_str(&Value::String(s.clone()).to_string()),
        Value::Array(a) => {
            out.push('[');
            for (i, x) in a.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                canonical(x, out);
            }
            out.push(']');
        }
        Value::Object(m) => {
            let mut keys: Vec<&String> = m.keys().collect();
            keys.sort();
            out.push('{');
            for (i, k) in keys.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                out.push_str(&Value::String((*k).clone()).to_string());
                out.push(':');
                canonical(&m[*k], out);
            }
            out.push('}');
        }
    }
}

/// 64-bit FNV-1a.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// First `len` (≤ 16) hex digits of the FNV-1a hash of the canonical text of `v`.
pub fn hash_hex(v: &impl serde::Serialize, len: usize) -> String {
    let v = serde_json::to_value(v).unwrap_or(Value::Null);
    let mut s = String::new();
    canonical(&v, &mut s);
    let hex = format!("{:016x}", fnv1a64(s.as_bytes()));
    hex[..len.min(16)].to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv_reference_values() {
        // Published FNV-1a 64 test vectors.
        assert_eq!(fnv1a64(b""), 0xcbf29ce484222325);
        assert_eq!(fnv1a64(b"a"), 0xaf63dc4c8601ec8c);
    }

    #[test]
    fn canonical_numbers_and_keys() {
        let a: Value = serde_json::from_str(r#"{"b":0.10,"a":-0.0,"c":[1,1e-1]}"#).unwrap();
        let mut s = String::new();
        canonical(&a, &mut s);
        assert_eq!(s, r#"{"a":0e0,"b":1e-1,"c":[1,1e-1]}"#);
    }
}

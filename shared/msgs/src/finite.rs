//! No aip message carries a NaN or an infinity: JSON has no such numbers (serde_json writes
//! `null`, which breaks the schema's `"type": "number"` and no receiver decodes), and no
//! receiver has a meaning for them. [`check`] walks any serialisable value and names the first
//! non-finite number by its path (`position[0] is NaN`); the encoders refuse such a message and
//! the decoders reject one (a postcard payload can carry the bits).
//!
//! The walk is a `serde::Serializer` that writes nothing: it sees every field the wire sees,
//! in the same order, with no allocation except the path of the field it reports.

use std::fmt::{self, Display};

use serde::ser::{self, Serialize};

/// The first non-finite number in `value`, by its path: `Err("position[1] is inf")`.
pub fn check<T: Serialize + ?Sized>(value: &T) -> Result<(), String> {
    let mut w = Walk { path: Vec::new() };
    value.serialize(&mut w).map_err(|e| e.0)
}

#[derive(Debug)]
struct Found(String);

impl Display for Found {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Found {}

impl ser::Error for Found {
    fn custom<T: Display>(msg: T) -> Self {
        Found(msg.to_string())
    }
}

enum Seg {
    Field(&'static str),
    Index(usize),
    Key,
}

struct Walk {
    path: Vec<Seg>,
}

impl Walk {
    fn number(&self, v: f64) -> Result<(), Found> {
        if v.is_finite() {
            return Ok(());
        }
        let mut s = String::new();
        for seg in &self.path {
            match seg {
                Seg::Field(f) => {
                    if !s.is_empty() {
                        s.push('.');
                    }
                    s.push_str(f);
                }
                Seg::Index(i) => s.push_str(&format!("[{i}]")),
                Seg::Key => s.push_str("[key]"),
            }
        }
        if s.is_empty() {
            s.push_str("the value");
        }
        Err(Found(format!("{s} is {v}: not a finite number")))
    }

    fn nested<T: Serialize + ?Sized>(&mut self, seg: Seg, value: &T) -> Result<(), Found> {
        self.path.push(seg);
        let r = value.serialize(&mut *self);
        self.path.pop();
        r
    }
}

/// A compound (sequence, tuple, map, struct) being walked: counts its elements for the path.
struct Compound<'a> {
    walk: &'a mut Walk,
    next: usize,
}

macro_rules! ignore {
    ($($name:ident: $t:ty),*) => {
        $(fn $name(self, _: $t) -> Result<(), Found> { Ok(()) })*
    };
}

impl<'a> ser::Serializer for &'a mut Walk {
    type Ok = ();
    type Error = Found;
    type SerializeSeq = Compound<'a>;
    type SerializeTuple = Compound<'a>;
    type SerializeTupleStruct = Compound<'a>;
    type SerializeTupleVariant = Compound<'a>;
    type SerializeMap = Compound<'a>;
    type SerializeStruct = Compound<'a>;
    type SerializeStructVariant = Compound<'a>;

    ignore!(serialize_bool: bool, serialize_i8: i8, serialize_i16: i16, serialize_i32: i32, serialize_i64: i64,
        serialize_u8: u8, serialize_u16: u16, serialize_u32: u32, serialize_u64: u64, serialize_char: char,
        serialize_str: &str, serialize_bytes: &[u8]);

    fn serialize_f32(self, v: f32) -> Result<(), Found> {
        self.number(v as f64)
    }
    fn serialize_f64(self, v: f64) -> Result<(), Found> {
        self.number(v)
    }
    fn serialize_none(self) -> Result<(), Found> {
        Ok(())
    }
    fn serialize_some<T: Serialize + ?Sized>(self, value: &T) -> Result<(), Found> {
        value.serialize(self)
    }
    fn serialize_unit(self) -> Result<(), Found> {
        Ok(())
    }
    fn serialize_unit_struct(self, _: &'static str) -> Result<(), Found> {
        Ok(())
    }
    fn serialize_unit_variant(self, _: &'static str, _: u32, _: &'static str) -> Result<(), Found> {
        Ok(())
    }
    fn serialize_newtype_struct<T: Serialize + ?Sized>(self, _: &'static str, value: &T) -> Result<(), Found> {
        value.serialize(self)
    }
    fn serialize_newtype_variant<T: Serialize + ?Sized>(
        self,
        _: &'static str,
        _: u32,
        variant: &'static str,
        value: &T,
    ) -> Result<(), Found> {
        self.nested(Seg::Field(variant), value)
    }
    fn serialize_seq(self, _: Option<usize>) -> Result<Compound<'a>, Found> {
        Ok(Compound { walk: self, next: 0 })
    }
    fn serialize_tuple(self, _: usize) -> Result<Compound<'a>, Found> {
        Ok(Compound { walk: self, next: 0 })
    }
    fn serialize_tuple_struct(self, _: &'static str, _: usize) -> Result<Compound<'a>, Found> {
        Ok(Compound { walk: self, next: 0 })
    }
    fn serialize_tuple_variant(self, _: &'static str, _: u32, _: &'static str, _: usize) -> Result<Compound<'a>, Found> {
        Ok(Compound { walk: self, next: 0 })
    }
    fn serialize_map(self, _: Option<usize>) -> Result<Compound<'a>, Found> {
        Ok(Compound { walk: self, next: 0 })
    }
    fn serialize_struct(self, _: &'static str, _: usize) -> Result<Compound<'a>, Found> {
        Ok(Compound { walk: self, next: 0 })
    }
    fn serialize_struct_variant(self, _: &'static str, _: u32, variant: &'static str, _: usize) -> Result<Compound<'a>, Found> {
        self.path.push(Seg::Field(variant));
        Ok(Compound { walk: self, next: usize::MAX })
    }
}

impl Compound<'_> {
    fn element<T: Serialize + ?Sized>(&mut self, value: &T) -> Result<(), Found> {
        let i = self.next;
        self.next += 1;
        self.walk.nested(Seg::Index(i), value)
    }
}

macro_rules! elements {
    ($($tr:ident :: $method:ident),*) => {
        $(impl ser::$tr for Compound<'_> {
            type Ok = ();
            type Error = Found;
            fn $method<T: Serialize + ?Sized>(&mut self, value: &T) -> Result<(), Found> {
                self.element(value)
            }
            fn end(self) -> Result<(), Found> {
                Ok(())
            }
        })*
    };
}

elements!(
    SerializeSeq::serialize_element,
    SerializeTuple::serialize_element,
    SerializeTupleStruct::serialize_field,
    SerializeTupleVariant::serialize_field
);

impl ser::SerializeMap for Compound<'_> {
    type Ok = ();
    type Error = Found;
    fn serialize_key<T: Serialize + ?Sized>(&mut self, key: &T) -> Result<(), Found> {
        self.walk.nested(Seg::Key, key)
    }
    fn serialize_value<T: Serialize + ?Sized>(&mut self, value: &T) -> Result<(), Found> {
        self.element(value)
    }
    fn end(self) -> Result<(), Found> {
        Ok(())
    }
}

impl ser::SerializeStruct for Compound<'_> {
    type Ok = ();
    type Error = Found;
    fn serialize_field<T: Serialize + ?Sized>(&mut self, key: &'static str, value: &T) -> Result<(), Found> {
        self.walk.nested(Seg::Field(key), value)
    }
    fn end(self) -> Result<(), Found> {
        Ok(())
    }
}

impl ser::SerializeStructVariant for Compound<'_> {
    type Ok = ();
    type Error = Found;
    fn serialize_field<T: Serialize + ?Sized>(&mut self, key: &'static str, value: &T) -> Result<(), Found> {
        self.walk.nested(Seg::Field(key), value)
    }
    fn end(self) -> Result<(), Found> {
        self.walk.path.pop();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{CommandState, JointTrajectory, RobotStatus, TrajectoryPoint, WristSample};

    #[test]
    fn names_the_first_non_finite_number_by_its_path() {
        let w = WristSample { stamp: 1.0, seq: 0, position: [0.0, f64::NAN, 0.0] };
        assert_eq!(check(&w).unwrap_err(), "position[1] is NaN: not a finite number");
        let w = WristSample { stamp: f64::NEG_INFINITY, seq: 0, position: [0.0; 3] };
        assert_eq!(check(&w).unwrap_err(), "stamp is -inf: not a finite number");
        assert!(check(&WristSample { stamp: 1.0, seq: 0, position: [1e300, -1e-300, 0.0] }).is_ok());
        let point = TrajectoryPoint { t: 0.0, q: vec![0.0; 7], qdot: vec![0.0; 7] };
        let mut c = JointTrajectory { joints: vec!["a".into(); 7], points: vec![point; 3] };
        assert!(check(&c).is_ok());
        c.points[2].qdot[6] = f64::INFINITY;
        assert_eq!(check(&c).unwrap_err(), "points[2].qdot[6] is inf: not a finite number");
        let s = RobotStatus { stamp: 0.0, id: 1, revision: 0, state: CommandState::Progress { fraction: f64::NAN } };
        assert_eq!(check(&s).unwrap_err(), "state.progress.fraction is NaN: not a finite number");
        assert!(check(&Some(f64::NAN)).is_err() && check(&None::<f64>).is_ok() && check(&2.5f32).is_ok());
        assert_eq!(check(&f32::NAN).unwrap_err(), "the value is NaN: not a finite number");
        let m = std::collections::BTreeMap::from([("a", 1.0), ("b", f64::NAN)]);
        assert_eq!(check(&m).unwrap_err(), "[1] is NaN: not a finite number");
    }
}

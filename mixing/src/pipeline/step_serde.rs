//! Serde for [`Step`]: the operation's keys and `p` in one table.
//!
//! `#[serde(flatten)]` would buffer the table and lose `deny_unknown_fields` on the operation
//! configs. Instead `p` is taken out of (or put into) the map as it streams past, and the rest
//! goes straight to [`Op`]'s derived, internally tagged impl, which still rejects unknown keys
//! and unknown ops by name.

use std::fmt;

use serde::de::value::StringDeserializer;
use serde::de::{DeserializeSeed, MapAccess, Visitor};
use serde::ser::{Impossible, SerializeMap, SerializeStruct};
use serde::{de, ser, Deserialize, Deserializer, Serialize, Serializer};

use super::{Op, Step};

const P: &str = "p";

impl<'de> Deserialize<'de> for Step {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let mut p = None;
        let op = Op::deserialize(TakeP { inner: deserializer, p: &mut p })?;
        Ok(Step { op, p: p.unwrap_or(1.0) })
    }
}

/// A deserializer that hands its map on without the `p` entry, which it stores.
struct TakeP<'a, D> {
    inner: D,
    p: &'a mut Option<f64>,
}

impl<'de, D: Deserializer<'de>> Deserializer<'de> for TakeP<'_, D> {
    type Error = D::Error;
    fn deserialize_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, D::Error> {
        self.inner.deserialize_map(TakePVisitor { visitor, p: self.p })
    }
    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes byte_buf option
        unit unit_struct newtype_struct seq tuple tuple_struct map struct enum identifier ignored_any
    }
}

struct TakePVisitor<'a, V> {
    visitor: V,
    p: &'a mut Option<f64>,
}

impl<'de, V: Visitor<'de>> Visitor<'de> for TakePVisitor<'_, V> {
    type Value = V::Value;
    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.visitor.expecting(f)
    }
    fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<V::Value, A::Error> {
        self.visitor.visit_map(TakePMap { map, p: self.p })
    }
}

struct TakePMap<'a, A> {
    map: A,
    p: &'a mut Option<f64>,
}

impl<'de, A: MapAccess<'de>> MapAccess<'de> for TakePMap<'_, A> {
    type Error = A::Error;
    fn next_key_seed<K: DeserializeSeed<'de>>(&mut self, seed: K) -> Result<Option<K::Value>, A::Error> {
        // Config keys are strings (TOML, JSON), so reading each key as one loses nothing.
        while let Some(key) = self.map.next_key::<String>()? {
            if key != P {
                return seed.deserialize(StringDeserializer::<A::Error>::new(key)).map(Some);
            }
            if self.p.is_some() {
                return Err(de::Error::duplicate_field(P));
            }
            *self.p = Some(self.map.next_value()?);
        }
        Ok(None)
    }
    fn next_value_seed<T: DeserializeSeed<'de>>(&mut self, seed: T) -> Result<T::Value, A::Error> {
        self.map.next_value_seed(seed)
    }
}

impl Serialize for Step {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        self.op.serialize(PutP { inner: serializer, p: self.p })
    }
}

/// A serializer that accepts one struct or map (an [`Op`] with its `op` tag) and writes `p`
/// right after the first entry, the tag.
struct PutP<S> {
    inner: S,
    p: f64,
}

/// The state of the struct or map being written; `p` is `None` once written.
struct PutPState<T> {
    inner: T,
    p: Option<f64>,
}

fn not_a_table<E: ser::Error>() -> E {
    E::custom("a pipeline step must serialise as a table")
}

macro_rules! reject {
    ($($method:ident($($arg:ty),*) -> $ret:ident;)*) => {$(
        fn $method(self, $(_: $arg),*) -> Result<Self::$ret, S::Error> {
            Err(not_a_table())
        }
    )*};
}

impl<S: Serializer> Serializer for PutP<S> {
    type Ok = S::Ok;
    type Error = S::Error;
    type SerializeSeq = Impossible<S::Ok, S::Error>;
    type SerializeTuple = Impossible<S::Ok, S::Error>;
    type SerializeTupleStruct = Impossible<S::Ok, S::Error>;
    type SerializeTupleVariant = Impossible<S::Ok, S::Error>;
    type SerializeMap = PutPState<S::SerializeMap>;
    type SerializeStruct = PutPState<S::SerializeStruct>;
    type SerializeStructVariant = Impossible<S::Ok, S::Error>;

    fn serialize_struct(self, name: &'static str, len: usize) -> Result<Self::SerializeStruct, S::Error> {
        Ok(PutPState { inner: self.inner.serialize_struct(name, len + 1)?, p: Some(self.p) })
    }
    fn serialize_map(self, len: Option<usize>) -> Result<Self::SerializeMap, S::Error> {
        Ok(PutPState { inner: self.inner.serialize_map(len.map(|n| n + 1))?, p: Some(self.p) })
    }
    fn is_human_readable(&self) -> bool {
        self.inner.is_human_readable()
    }

    reject! {
        serialize_bool(bool) -> Ok;
        serialize_i8(i8) -> Ok;
        serialize_i16(i16) -> Ok;
        serialize_i32(i32) -> Ok;
        serialize_i64(i64) -> Ok;
        serialize_u8(u8) -> Ok;
        serialize_u16(u16) -> Ok;
        serialize_u32(u32) -> Ok;
        serialize_u64(u64) -> Ok;
        serialize_f32(f32) -> Ok;
        serialize_f64(f64) -> Ok;
        serialize_char(char) -> Ok;
        serialize_str(&str) -> Ok;
        serialize_bytes(&[u8]) -> Ok;
        serialize_none() -> Ok;
        serialize_unit() -> Ok;
        serialize_unit_struct(&'static str) -> Ok;
        serialize_unit_variant(&'static str, u32, &'static str) -> Ok;
        serialize_seq(Option<usize>) -> SerializeSeq;
        serialize_tuple(usize) -> SerializeTuple;
        serialize_tuple_struct(&'static str, usize) -> SerializeTupleStruct;
        serialize_tuple_variant(&'static str, u32, &'static str, usize) -> SerializeTupleVariant;
        serialize_struct_variant(&'static str, u32, &'static str, usize) -> SerializeStructVariant;
    }
    fn serialize_some<T: ?Sized + Serialize>(self, _: &T) -> Result<S::Ok, S::Error> {
        Err(not_a_table())
    }
    fn serialize_newtype_struct<T: ?Sized + Serialize>(
        self,
        _: &'static str,
        _: &T,
    ) -> Result<S::Ok, S::Error> {
        Err(not_a_table())
    }
    fn serialize_newtype_variant<T: ?Sized + Serialize>(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: &T,
    ) -> Result<S::Ok, S::Error> {
        Err(not_a_table())
    }
}

impl<T: SerializeStruct> SerializeStruct for PutPState<T> {
    type Ok = T::Ok;
    type Error = T::Error;
    fn serialize_field<V: ?Sized + Serialize>(
        &mut self,
        key: &'static str,
        value: &V,
    ) -> Result<(), T::Error> {
        self.inner.serialize_field(key, value)?;
        match self.p.take() {
            Some(p) => self.inner.serialize_field(P, &p),
            None => Ok(()),
        }
    }
    fn skip_field(&mut self, key: &'static str) -> Result<(), T::Error> {
        self.inner.skip_field(key)
    }
    fn end(mut self) -> Result<T::Ok, T::Error> {
        if let Some(p) = self.p.take() {
            self.inner.serialize_field(P, &p)?;
        }
        self.inner.end()
    }
}

impl<T: SerializeMap> SerializeMap for PutPState<T> {
    type Ok = T::Ok;
    type Error = T::Error;
    fn serialize_key<K: ?Sized + Serialize>(&mut self, key: &K) -> Result<(), T::Error> {
        self.inner.serialize_key(key)
    }
    fn serialize_value<V: ?Sized + Serialize>(&mut self, value: &V) -> Result<(), T::Error> {
        self.inner.serialize_value(value)?;
        match self.p.take() {
            Some(p) => self.inner.serialize_entry(P, &p),
            None => Ok(()),
        }
    }
    fn end(mut self) -> Result<T::Ok, T::Error> {
        if let Some(p) = self.p.take() {
            self.inner.serialize_entry(P, &p)?;
        }
        self.inner.end()
    }
}

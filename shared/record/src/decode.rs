//! JSON records back into messages. JSON has no NaN, so the writer's `null` for a non-finite
//! float must come back as NaN: a deserializer over `serde_json::Value` that reads `null` as NaN
//! where a float is expected and is otherwise serde_json's reading of the same value.

use serde::de::{self, DeserializeOwned, IntoDeserializer, Visitor};
use serde::forward_to_deserialize_any;
use serde_json::Value;

/// A message from its JSON record.
pub fn decode<M: DeserializeOwned>(json: &[u8]) -> Result<M, serde_json::Error> {
    let value: Value = serde_json::from_slice(json)?;
    M::deserialize(Lenient(&value))
}

struct Lenient<'a>(&'a Value);

impl<'de, 'a> de::Deserializer<'de> for Lenient<'a> {
    type Error = serde_json::Error;

    fn deserialize_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Self::Error> {
        match self.0 {
            Value::Null => visitor.visit_unit(),
            Value::Bool(b) => visitor.visit_bool(*b),
            Value::Number(n) => {
                if let Some(u) = n.as_u64() {
                    visitor.visit_u64(u)
                } else if let Some(i) = n.as_i64() {
                    visitor.visit_i64(i)
                } else {
                    visitor.visit_f64(n.as_f64().unwrap_or(f64::NAN))
                }
            }
            Value::String(s) => visitor.visit_str(s),
            Value::Array(items) => visitor.visit_seq(Items(items.iter())),
            Value::Object(fields) => visitor.visit_map(Fields {
                fields: fields.iter(),
                value: None,
            }),
        }
    }

    fn deserialize_f64<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Self::Error> {
        match self.0 {
            Value::Null => visitor.visit_f64(f64::NAN),
            _ => self.deserialize_any(visitor),
        }
    }

    fn deserialize_f32<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Self::Error> {
        match self.0 {
            Value::Null => visitor.visit_f32(f32::NAN),
            _ => self.deserialize_any(visitor),
        }
    }

    fn deserialize_option<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Self::Error> {
        match self.0 {
            Value::Null => visitor.visit_none(),
            _ => visitor.visit_some(self),
        }
    }

    fn deserialize_enum<V: Visitor<'de>>(
        self,
        _name: &'static str,
        _variants: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, Self::Error> {
        // The messages' enums are unit variants, written by name.
        match self.0 {
            Value::String(s) => visitor.visit_enum(s.as_str().into_deserializer()),
            other => Err(de::Error::invalid_type(
                unexpected(other),
                &"a variant name",
            )),
        }
    }

    forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 char str string bytes byte_buf unit
        unit_struct newtype_struct seq tuple tuple_struct map struct identifier ignored_any
    }
}

fn unexpected(value: &Value) -> de::Unexpected<'_> {
    match value {
        Value::Null => de::Unexpected::Unit,
        Value::Bool(b) => de::Unexpected::Bool(*b),
        Value::Number(_) => de::Unexpected::Other("a number"),
        Value::String(s) => de::Unexpected::Str(s),
        Value::Array(_) => de::Unexpected::Seq,
        Value::Object(_) => de::Unexpected::Map,
    }
}

struct Items<'a>(std::slice::Iter<'a, Value>);

impl<'de, 'a> de::SeqAccess<'de> for Items<'a> {
    type Error = serde_json::Error;

    fn next_element_seed<T: de::DeserializeSeed<'de>>(
        &mut self,
        seed: T,
    ) -> Result<Option<T::Value>, Self::Error> {
        self.0
            .next()
            .map(|v| seed.deserialize(Lenient(v)))
            .transpose()
    }

    fn size_hint(&self) -> Option<usize> {
        Some(self.0.len())
    }
}

struct Fields<'a> {
    fields: serde_json::map::Iter<'a>,
    value: Option<&'a Value>,
}

impl<'de, 'a> de::MapAccess<'de> for Fields<'a> {
    type Error = serde_json::Error;

    fn next_key_seed<K: de::DeserializeSeed<'de>>(
        &mut self,
        seed: K,
    ) -> Result<Option<K::Value>, Self::Error> {
        match self.fields.next() {
            Some((key, value)) => {
                self.value = Some(value);
                seed.deserialize(key.as_str().into_deserializer()).map(Some)
            }
            None => Ok(None),
        }
    }

    fn next_value_seed<V: de::DeserializeSeed<'de>>(
        &mut self,
        seed: V,
    ) -> Result<V::Value, Self::Error> {
        let value = self
            .value
            .take()
            .ok_or_else(|| de::Error::custom("a value without its key"))?;
        seed.deserialize(Lenient(value))
    }
}

#[cfg(test)]
mod tests {
    use trackdrop_messages::{
        GimbalMode, GimbalRateCommand, GuidanceSetpoint, Header, Name, SetpointKind, Track,
        TrackStatus, Tracks,
    };

    use super::*;

    #[test]
    fn messages_come_back_bit_for_bit_nan_included() {
        let mut tracks = Tracks {
            header: Header {
                stamp_ns: 123_456_789_012,
                seq: 7,
                source: Name::new("fusion").unwrap(),
            },
            primary_id: 3,
            has_primary: true,
            ..Default::default()
        };
        tracks
            .tracks
            .push(Track {
                id: 3,
                status: TrackStatus::Coasting,
                position_ned_m: [0.1 + 0.2, -1.0 / 3.0, 1e-300],
                velocity_ned_m_s: [f64::NAN, 2.0, f64::MIN_POSITIVE],
                quality: 0.3,
                ..Default::default()
            })
            .unwrap();
        let json = serde_json::to_vec(&tracks).unwrap();
        let back: Tracks = decode(&json).unwrap();
        let (a, b) = (
            &tracks.tracks.iter().next().unwrap(),
            &back.tracks.iter().next().unwrap(),
        );
        assert!(b.velocity_ned_m_s[0].is_nan());
        for i in 0..3 {
            assert_eq!(a.position_ned_m[i].to_bits(), b.position_ned_m[i].to_bits());
        }
        assert_eq!(a.velocity_ned_m_s[1..], b.velocity_ned_m_s[1..]);
        assert_eq!(
            (back.header, back.primary_id, b.status, b.quality),
            (tracks.header, 3, TrackStatus::Coasting, 0.3)
        );

        let setpoint = GuidanceSetpoint {
            kind: SetpointKind::Position,
            yaw_rad: f64::NAN,
            ..Default::default()
        };
        let back: GuidanceSetpoint = decode(&serde_json::to_vec(&setpoint).unwrap()).unwrap();
        assert!(back.yaw_rad.is_nan() && back.kind == SetpointKind::Position);
        let command = GimbalRateCommand {
            mode: GimbalMode::Search,
            ..Default::default()
        };
        assert_eq!(
            decode::<GimbalRateCommand>(&serde_json::to_vec(&command).unwrap()).unwrap(),
            command
        );
    }

    #[test]
    fn a_record_of_another_shape_is_an_error_not_a_guess() {
        assert!(decode::<Tracks>(br#"{"header": 5}"#).is_err());
        assert!(decode::<GimbalRateCommand>(br#"{"mode": "Sideways"}"#).is_err());
        assert!(decode::<GimbalRateCommand>(b"not json").is_err());
    }
}
